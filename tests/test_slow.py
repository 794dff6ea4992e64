"""Slow checks at a larger size (./dev test-slow)."""

import numpy as np
import pytest

from dnet_jax import energy, generate, response
from dnet_jax.minimise import fire as relax


@pytest.mark.slow
def test_moduli_at_64sq_match_fire_and_paper_scale():
    net, _ = generate.build(generate.NetworkSpec(n_matrix=64**2, M=3.0, mu_m=0.2, seed=0))
    rep = response.modulus_report(net)
    st = relax.FireSettings(force_tol=1e-11, max_steps=10**6)
    h = 1e-4
    sig = []
    for e in (h, -h):
        box = energy.strained_box(net.box, e)
        r = relax.relax_jit(net, box, None, st)
        assert bool(r.converged)
        sig.append(energy.stress_yy(net, r.positions, box))
    g_fd = (sig[0] - sig[1]) / (2 * h)
    np.testing.assert_allclose([rep["G_D"], rep["G_S"], rep["G_M"]], g_fd, rtol=1e-5)
    # the paper's ratios at this point are 1.47 and 3.11; a 64^2 network is within a few %
    assert 1.3 < rep["G_D/G_S"] < 1.65 and 2.7 < rep["G_D/G_M"] < 3.6


@pytest.mark.slow
def test_generation_at_64sq_is_reproducible():
    spec = generate.NetworkSpec(n_matrix=64**2, M=5.0, seed=4)
    a, b = generate.build(spec)[0], generate.build(spec)[0]
    for f in ("positions", "bonds", "l0"):
        assert np.array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
