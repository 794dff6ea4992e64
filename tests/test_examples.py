"""The ``Examples:`` sections of the modules' docstrings run as tests (doctest): every module of
the package whose docstrings have one (found by walking the package, so a new module's examples
run without being listed here)."""

import doctest
import importlib
import pkgutil

import pytest

import dnet_jax


def _modules_with_examples():
    names = [m.name for m in pkgutil.walk_packages(dnet_jax.__path__, "dnet_jax.")
             if not m.name.endswith(".__main__")]  # (importing it runs the command)
    out = []
    for name in sorted(names):
        module = importlib.import_module(name)
        finder = doctest.DocTestFinder()
        if any(t.examples for t in finder.find(module)):
            out.append(name)
    return out


MODULES = _modules_with_examples()
# modules whose examples compile large programs (the implicit-gradient example: FIRE, Newton
# and CG, forward and backward, 10 s; the propagator's: FIRE, Newton and the sparse response,
# 7 s): in the slow suite, to keep the default one under 4 min
SLOW = {"dnet_jax.implicit", "dnet_jax.propagator"}


def test_the_package_has_examples():
    assert {"dnet_jax.sweep", "dnet_jax.workers", "dnet_jax.analysis"} <= set(MODULES)


@pytest.mark.parametrize("name", [pytest.param(m, marks=pytest.mark.slow) if m in SLOW else m
                                  for m in MODULES])
def test_docstring_examples(name):
    import jax

    jax.config.update("jax_enable_x64", True)  # what the entry points choose
    result = doctest.testmod(importlib.import_module(name),
                             optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
