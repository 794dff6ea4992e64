"""The ``Examples:`` sections of the package's docstrings run as tests (doctest): every module
of the package, found by walking it, so a new module's examples run without being listed here.
Each module's examples run as one test, in the order doctest finds them; the few examples that
compile large programs (``SLOW``) run as tests of their own in the slow suite."""

import doctest
import importlib
import pkgutil

import pytest

import dnet_jax

# examples that compile large programs, in the slow suite to keep the default one under 4 min
# (all examples run in one pytest worker: --dist loadfile). Times on this machine, one core:
# the implicit gradient (FIRE, Newton and CG, forward and backward, 10 s); the propagator
# (FIRE, Newton and the sparse response, 7 s); network generation (7 to 11 s); stretches,
# sweeps, cascades and design steps (5 to 15 s each)
SLOW = {
    "dnet_jax.response.implicit", "dnet_jax.response.propagator", "dnet_jax.scenes.propagator",
    "dnet_jax.breaking.overdamped.overdamped_cascade", "dnet_jax.generate.double_network",
    "dnet_jax.generate.matrix_network", "dnet_jax.minimise.newton.relax_warm",
    "dnet_jax.response.linear.equilibrate", "dnet_jax.scenes.stretch.stretch_batch",
    "dnet_jax.design.surrogate.neighbour_setup", "dnet_jax.design.surrogate.neighbour_amplitude",
    "dnet_jax.design.study.objectives", "dnet_jax.response.bond_removal.removal_propagators",
    "dnet_jax.design.study.optimise", "dnet_jax.design.study.pareto_front",
    "dnet_jax.sweep.runner.run_sweep", "dnet_jax.analysis.damage.sweep_damage",
    "dnet_jax.sweep.workers.run_point",
    "dnet_jax.sweep.workers.run_batch",
    "dnet_jax.sweep.workers.dask_executor",
    "dnet_jax.cli.networks.cmd_generate", "dnet_jax.cli.runs.cmd_stretch",
    "dnet_jax.cli.runs.cmd_sweep", "dnet_jax.cli.networks.cmd_propagator",
    "dnet_jax.cli.networks.plot_run", "dnet_jax.cli.scenes.cmd_cycle",
    # each compiles a CHOLMOD or CG program of its own (1 to 3 s): slow to keep the default
    # suite under 4 min (measured: 4 min 07 s on a clean clone with them)
    "dnet_jax.linalg.factor.factorise", "dnet_jax.linalg.factor.build",
    "dnet_jax.linalg.factor.wrap", "dnet_jax.linalg.factor.apply",
    "dnet_jax.linalg.factor.remove_broken", "dnet_jax.linalg.cg.factor_solve",
    "dnet_jax.response.linear.newton_refine", "dnet_jax.response.bond_removal.removal_response",
    "dnet_jax.minimise.fire.fire_minimizer",
}


def _is_slow(test_name: str) -> bool:
    return any(test_name == s or test_name.startswith(s + ".") for s in SLOW)


def _examples():
    """``(module, slow, [doctest names])`` for every module with examples."""
    names = [m.name for m in pkgutil.walk_packages(dnet_jax.__path__, "dnet_jax.")
             if not m.name.endswith(".__main__")]  # (importing it runs the command)
    out = []
    for name in sorted(names):
        module = importlib.import_module(name)
        tests = [t.name for t in doctest.DocTestFinder().find(module) if t.examples]
        fast = [t for t in tests if not _is_slow(t)]
        if fast:
            out.append(pytest.param(name, False, id=name))
        for t in sorted(set(tests) - set(fast)):
            out.append(pytest.param(name, True, id=t, marks=pytest.mark.slow))
    return out


EXAMPLES = _examples()


def test_the_package_has_examples():
    ids = {p.id for p in EXAMPLES}
    assert {"dnet_jax.sweep.grid", "dnet_jax.sweep.workers", "dnet_jax.analysis.observables"} <= ids
    assert {"dnet_jax.design.study.optimise", "dnet_jax.response.implicit.equilibrium"} <= ids


@pytest.mark.parametrize("module, slow", EXAMPLES)
def test_docstring_examples(module, slow, request):
    import jax

    jax.config.update("jax_enable_x64", True)  # what the entry points choose
    # the one slow docstring this test stands for, or all of the module's fast ones
    want = request.node.callspec.id
    tests = [t for t in doctest.DocTestFinder().find(importlib.import_module(module))
             if t.examples and (t.name == want if slow else not _is_slow(t.name))]
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS)
    for t in tests:
        runner.run(t)
    result = runner.summarize(verbose=False)
    assert tests and result.attempted > 0 and result.failed == 0
