"""The ``Examples:`` sections of the modules' docstrings run as tests (doctest)."""

import doctest

import pytest

from dnet_jax import _jax_md, factor, newton, run, sweep, tangent


@pytest.mark.parametrize("module", [tangent, factor, newton, _jax_md, run, sweep], ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
