"""Shared fixtures. The entry point chooses precision: tests run in float64.

Networks are small (N_M = 400, M = 3: N_S = 44) and built once per session, so each jitted
function compiles once.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dnet_jax import generate  # noqa: E402
from dnet_jax.network import make_network  # noqa: E402

SMALL = dict(n_matrix=400, M=3.0, mu_m=0.2, lam_m=3.0)


@pytest.fixture(scope="session")
def double_built():
    return generate.build(generate.NetworkSpec(network="double", seed=11, **SMALL))


@pytest.fixture(scope="session")
def double_net(double_built):
    return double_built[0]


@pytest.fixture(scope="session")
def sacrificial_net():
    return generate.build(generate.NetworkSpec(network="single-s", seed=11, **SMALL))[0]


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
