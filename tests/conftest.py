"""Shared fixtures. The entry point chooses precision: tests run in float64.

Networks are small (N_M = 400, M = 3: N_S = 44) and built once per session, so each jitted
function compiles once.
"""

import os
import tempfile

# XLA:CPU's older (non-"fusion emitter") kernel generator: the suite's time is mostly
# compilation, which this halves (a Newton relaxation: 5.5 s -> 3.0 s on one core), and the
# compiled runs of the test networks were no slower (at N_M = 64^2 FIRE runs 1.3x slower:
# a setting for the tests only; measured on this machine, docs/tests.md). Results differ from
# the default's by round-off (1e-12 in break strains), well inside every test's tolerance.
# Set before JAX starts its backend; child processes inherit it.
os.environ["XLA_FLAGS"] = " ".join(
    f for f in (os.environ.get("XLA_FLAGS", ""), "--xla_cpu_use_fusion_emitters=false") if f)

import jax

jax.config.update("jax_enable_x64", True)

# One persistent compilation cache per test run (not kept between runs), shared by the pytest
# workers and the child processes some tests start (kill -9 and resume, the CLI): a
# computation compiled once in the run is loaded, not recompiled, by another process. Every
# computation is cached, however quick to compile: network generation runs jax-md's neighbour
# lists eagerly, a few hundred small programs (about 20 s of compilation per process).
_OWN_CACHE = "DNET_TEST_JAX_CACHE" not in os.environ  # made here: removed when the run ends
if _OWN_CACHE:
    _run = os.environ.get("PYTEST_XDIST_TESTRUNUID")  # the same in every worker of a run
    os.environ["DNET_TEST_JAX_CACHE"] = (
        os.path.join(tempfile.gettempdir(), f"dnet-jax-cache-{_run}") if _run
        else tempfile.mkdtemp(prefix="dnet-jax-cache-"))
os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ["DNET_TEST_JAX_CACHE"]
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "-1"
jax.config.update("jax_compilation_cache_dir", os.environ["DNET_TEST_JAX_CACHE"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dnet_jax import generate, io, toy  # noqa: E402
from dnet_jax.network import make_network  # noqa: E402

SMALL = dict(n_matrix=400, M=3.0, mu_m=0.2, lam_m=3.0)


DATA = os.path.join(os.path.dirname(__file__), "data")
NETWORK_FILES = toy.NETWORK_FILES
"""The test networks, as `generate.build` makes them from ``SMALL`` and seed 11, shipped in
the package (`dnet_jax.toy`: generation costs each pytest worker about 20 s; test_generate
checks that they are still what generation makes)."""


@pytest.fixture(scope="session")
def double_built():
    return generate.build(generate.NetworkSpec(network="double", seed=11, **SMALL))


@pytest.fixture(scope="session")
def double_net():
    return io.load_network(NETWORK_FILES["double"])[0]


@pytest.fixture(scope="session")
def sacrificial_net():
    return io.load_network(NETWORK_FILES["single-s"])[0]


def triangular_lattice(nx=4, ny=4, a=1.0, mu=1.0):
    """A periodic triangular lattice: rows of nx nodes, ny rows (ny even), spacing a.

    Uniform strain is an exact equilibrium by symmetry, so stress and modulus are analytic.
    """
    h = a * np.sqrt(3) / 2
    lx, ly = nx * a, ny * h
    pos, idx = [], {}
    for j in range(ny):
        for i in range(nx):
            idx[i, j] = len(pos)
            pos.append([(i + 0.5 * (j % 2)) * a / lx, j * h / ly])
    bonds = []
    for j in range(ny):
        for i in range(nx):
            bonds.append((idx[i, j], idx[(i + 1) % nx, j]))
            if j % 2 == 0:
                up = [(i, j + 1), ((i - 1) % nx, j + 1)]
            else:
                up = [(i, j + 1), ((i + 1) % nx, j + 1)]
            for (ii, jj) in up:
                bonds.append((idx[ii, jj % ny], idx[i, j]))
    return make_network(np.array(pos), np.diag([lx, ly]), np.array(bonds), a, mu, 0.5, 0,
                        dtype=jnp.float64)


@pytest.fixture(scope="session")
def lattice():
    return triangular_lattice()


@pytest.fixture(autouse=True)
def _close_figures():
    """Close the figures a test (or a docstring example) opened: pyplot keeps every figure
    until closed, and a worker that runs many plotting examples warns past 20."""
    yield
    import sys
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")


def pytest_sessionfinish(session, exitstatus):
    """The run's compilation cache is the run's: the process that made it (the controller of
    a run with workers, which hands it to them, or a run without) removes it at the end."""
    if _OWN_CACHE and not hasattr(session.config, "workerinput"):
        import shutil

        shutil.rmtree(os.environ["DNET_TEST_JAX_CACHE"], ignore_errors=True)
