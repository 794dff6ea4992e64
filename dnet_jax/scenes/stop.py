"""The stop rule of a stretch, fed one event at a time: why a run ended (`STOP_REASONS`).

A stretch runs until no intact bond is left, the minimiser cannot follow the network (a run of
unconverged events), the stress has fallen after the peak, or the strain limit is reached
(`scenes.parts.StopSettings`). The stress is the one the protocol's loading reports.
"""

from __future__ import annotations

import numpy as np

from .parts import reached


STOP_REASONS = ("no_intact_bonds", "stalled", "stress_drop", "max_strain")
"""Why a stretch stopped (`StopRule.reason`), in the order the rule tests them: no intact bond
is left; ``max_unconverged`` consecutive unconverged events (the minimiser cannot follow the
network); the stress fell below ``stop_fraction`` of its peak after a break; ``max_strain``
reached."""


class StopRule:
    """The stop rule, fed one event at a time (constant cost per event): stop when no intact
    bond is left, at ``max_strain``, once the stress has fallen below ``stop_fraction`` of its
    peak after at least one break, or after ``max_unconverged`` consecutive unconverged events
    (before or after the first break: a relaxation that misses its tolerance is no
    equilibrium, whether or not a bond broke). ``reason`` names the rule that stopped the
    run (`STOP_REASONS`; ``None`` while it runs).

    Examples:
        >>> from types import SimpleNamespace
        >>> import numpy as np
        >>> from dnet_jax.scenes import StretchProtocol
        >>> rule = StopRule(StretchProtocol(max_strain=0.02))
        >>> def event(eps, sigma, broke=False):
        ...     return SimpleNamespace(eps=eps, stress=np.full((3, 2, 2), sigma), broke=broke,
        ...                            converged=True, n_intact=np.array([10, 20]))
        >>> rule.update(event(0.01, 1.0)), rule.reason
        (False, None)
        >>> rule.update(event(0.02, 2.0)), rule.reason
        (True, 'max_strain')
    """

    def __init__(self, protocol, events=()):
        self.protocol = protocol
        self.peak, self.broke, self.stop = -float("inf"), False, False
        self.unconverged = 0
        self.reason = None
        for e in events:
            self.update(e)

    def update(self, event) -> bool:
        sig = float(self.protocol.loading.reported(np.asarray(event.stress))[0])
        self.peak = max(self.peak, sig)
        self.broke = self.broke or bool(event.broke)
        p = self.protocol.stop
        self.unconverged = 0 if bool(event.converged) else self.unconverged + 1
        tests = {
            "no_intact_bonds": int(np.sum(event.n_intact)) == 0,
            "stalled": p.max_unconverged > 0 and self.unconverged >= p.max_unconverged,
            "stress_drop": self.broke and self.peak > 0 and sig < p.stop_fraction * self.peak,
            # as the kernel sees its target
            "max_strain": bool(reached(float(event.eps), p.max_strain,
                                       float(self.protocol.stepping.d_eps)))}
        self.reason = next((name for name in STOP_REASONS if tests[name]), None)
        self.stop = self.reason is not None
        return self.stop


def should_stop(events, protocol) -> bool:
    """The stop rule on a whole event list (see `StopRule`).

    Examples:
        >>> from types import SimpleNamespace
        >>> import numpy as np
        >>> from dnet_jax.scenes import StretchProtocol
        >>> ev = lambda eps, s, broke: SimpleNamespace(eps=eps, stress=np.full((3, 2, 2), s),
        ...                                           broke=broke, converged=True,
        ...                                           n_intact=np.array([5, 9]))
        >>> should_stop([ev(0.1, 1.0, False), ev(0.2, 2.0, True)], StretchProtocol())
        False
        >>> should_stop([ev(0.1, 1.0, False), ev(0.2, 2.0, True), ev(0.3, 1e-4, True)],
        ...             StretchProtocol())                   # below 1e-3 of the peak
        True
    """
    return StopRule(protocol, events).stop
