"""The protocol of a scene, in parts: the loading, the stepping, the cascade rule, the minimiser
and the stop settings; the strict defaults, named presets, and the flat form that files save.

The strict protocol (``docs/model.md``) steps the strain by ``d_eps``, relaxes to rms force
``force_tol``, locates a multiple crossing to ``root_tol`` in strain and runs cascades by the
quasistatic rule. A `StretchProtocol` holds that as five objects, each owning its settings:

* ``loading`` (`dnet_jax.loading`, default `UNIAXIAL`): control parameter -> boundary condition;
* ``stepping`` (`scenes.parts.Stepping`): grid step, crossing location, warm starts, jumps;
* ``cascade`` (`scenes.parts.Cascade`): the cascade rule and its integrator;
* ``minimiser``: `FireSettings` or `NewtonSettings`, which own everything about themselves
  (their event start, CHOLMOD and its retries, the FIRE fallback);
* ``stop`` (`scenes.parts.StopSettings`): the stop rule's settings.

Two ways to build one, the same protocol: from the parts, or from the *flat* keywords that
run files, sweep manifests and the command line use (``StretchProtocol(d_eps=5e-3,
minimiser="newton")``). ``protocol.flat()`` gives the flat form back; it is what a file saves
(`io.spec_dict`, which leaves out fields at their ``QUIET_DEFAULTS``), so files written before
the protocol had parts read as they are and sweep point ids do not change. A protocol whose
minimiser has settings the flat form has no field for cannot be saved (``flat`` says which).
Settings are saved with every run file.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp

from ..breaking import CASCADE_RULES, OVERDAMPED_SCHEMES
from ..loading import UNIAXIAL, Loading, as_loading
from ..minimise.newton import FACTORS, NEWTON_FLAT_DEFAULTS, NewtonSettings  # noqa: F401
from ..minimise.fire import FireSettings
from ..minimise.result import Minimiser, NotFlatError
from .parts import (CASCADE_MINIMISERS, LOCATES, ROOT_METHODS, WARM_STARTS,  # noqa: F401
                    Cascade, Stepping, StopSettings)
from .stop import STOP_REASONS, StopRule, should_stop  # noqa: F401 (re-exported)

MINIMISERS = {"fire": FireSettings, "newton": NewtonSettings}
"""The minimisers by their flat name."""
DENSE_STRAIN = 0.01
"""Below this strain every step is relaxed and recorded even with ``max_skip > 1``: the initial
slope ``G`` is fitted there (``analysis.failure``'s ``g_strain``)."""

# flat name -> field of each part
_STEPPING = {k: k for k in ("d_eps", "root_tol", "locate", "root_method", "warm_start",
                            "max_skip", "max_root_trials")}
_CASCADE = {"cascade": "rule", "cascade_minimiser": "minimiser",
            "cascade_factor_limit": "factor_limit", "handoff": "handoff",
            "handoff_margin": "handoff_margin", "overdamped_scheme": "scheme",
            "overdamped_atol": "atol", "cascade_coarse_tol": "coarse_tol",
            "cascade_coarse_margin": "coarse_margin"}
_STOP = {k: k for k in ("max_strain", "stop_fraction", "max_unconverged")}
_MINIMISER = ("minimiser", "force_tol", "max_fire_steps", "fire_alpha") + tuple(
    NEWTON_FLAT_DEFAULTS)
FLAT_FIELDS = tuple(_STEPPING) + tuple(_CASCADE) + tuple(_STOP) + _MINIMISER + ("loading",)
"""Every keyword of the flat form."""

QUIET_DEFAULTS = (("fire_alpha", 0.1), ("overdamped_scheme", "heun"), ("overdamped_atol", 0.0),
                  ("cascade_factor_limit", 64), ("loading", "uniaxial"),
                  ("cascade_coarse_tol", 0.0), ("cascade_coarse_margin", 0.01))
"""Flat fields added after protocols were first saved, left out of a saved protocol at these
values (`io.spec_dict`): earlier run files, sweep manifests and point ids stay valid.
``overdamped_scheme`` is saved where the cascade is overdamped and its scheme is not Heun; its
default is RKC since dnet_jax 0.2.0, so a saved overdamped protocol without it ran Heun
(`saved_protocol`), and a protocol with another cascade rule saves no scheme (it has none to
use: `StretchProtocol.saved`)."""


def saved_protocol(flat: dict) -> dict:
    """A flat protocol as a file saved it, with the scheme it ran made explicit: an overdamped
    cascade saved without ``overdamped_scheme`` ran Heun, the default before dnet_jax 0.2.0
    (files, sweep manifests and their point ids from before keep what they ran);
    `StretchProtocol.from_saved` builds the protocol of it.

    Examples:
        >>> saved_protocol({"cascade": "overdamped"})["overdamped_scheme"]
        'heun'
        >>> StretchProtocol(cascade="overdamped").cascade.scheme       # a new protocol: RKC
        'rkc'
        >>> "overdamped_scheme" in saved_protocol({"cascade": "quasistatic"})
        False
    """
    out = dict(flat)
    if out.get("cascade") == "overdamped":
        out.setdefault("overdamped_scheme", "heun")
    return out


def _check_flat(flat: dict) -> None:
    """The flat minimiser fields' checks, with the flat names in the messages."""
    checks = {
        "force_tol": (lambda v: 0 < v < 1e-2, "force_tol must lie in (0, 1e-2), got {}"),
        "max_fire_steps": (lambda v: isinstance(v, int) and v >= 1,
                           "max_fire_steps must be an integer >= 1, got {}"),
        "fire_alpha": (lambda v: 0 < v < 1, "fire_alpha must lie in (0, 1), got {}"),
        "low_rank": (lambda v: isinstance(v, int) and v >= 0,
                     "low_rank must be an integer >= 0, got {}"),
        "renew_cg": (lambda v: isinstance(v, int) and v >= 0,
                     "renew_cg must be an integer >= 0, got {}"),
        "forcing": (lambda v: 0 <= v < 1, "forcing must lie in [0, 1), got {}")}
    for key, (ok, msg) in checks.items():
        if key in flat and not ok(flat[key]):
            raise ValueError(msg.format(flat[key]))


def _minimiser_of(flat: dict):
    _check_flat(flat)
    name = flat.get("minimiser", "fire")
    if name not in MINIMISERS:
        raise ValueError(f"minimiser must be one of {list(MINIMISERS)}, got {name!r}")
    if name == "fire":
        # Newton's fields mean nothing to FIRE; the flat form keeps them at their defaults
        NewtonSettings.from_flat(flat)
        odd = {k: flat[k] for k in NEWTON_FLAT_DEFAULTS
               if k in flat and flat[k] != NEWTON_FLAT_DEFAULTS[k]}
        if odd:
            raise ValueError(f"{sorted(odd)} are settings of the Newton minimiser; with "
                             f"minimiser 'fire' leave them at their defaults, or use "
                             f"minimiser 'newton'")
    return MINIMISERS[name].from_flat(flat)


class StretchProtocol(eqx.Module):
    """A protocol (module docstring): ``loading``, ``stepping``, ``cascade``, ``minimiser``,
    ``stop``; the defaults are the strict paper protocol.

    Build it from parts, or from the flat keywords (``StretchProtocol.FLAT_FIELDS``: the
    fields of the parts under the names files save, ``force_tol``, ``max_fire_steps`` and
    ``fire_alpha`` of the minimiser, ``minimiser="fire"|"newton"`` and Newton's ``factor``,
    ``cholmod``, ``low_rank``, ``forcing``, ``renew_cg``, `NewtonSettings.from_flat`); flat
    keywords given with parts override those parts' fields.

    Examples:
        >>> p = StretchProtocol(d_eps=5e-3, max_strain=1.0)     # the strict protocol otherwise
        >>> p.cascade.rule, p.stepping.locate, type(p.minimiser).__name__
        ('quasistatic', 'multiple', 'FireSettings')
        >>> q = StretchProtocol(stepping=Stepping(d_eps=5e-3), stop=StopSettings(max_strain=1.0))
        >>> q == p, p.flat()["d_eps"], p.flat()["minimiser"]
        (True, 0.005, 'fire')
        >>> StretchProtocol(cascade="avalanche")
        Traceback (most recent call last):
        ...
        ValueError: cascade must be one of ['all', 'overdamped', 'quasistatic'], got 'avalanche'
    """

    loading: Loading = eqx.field(static=True)
    stepping: Stepping
    cascade: Cascade
    minimiser: Minimiser
    stop: StopSettings

    FLAT_FIELDS = FLAT_FIELDS
    quiet_defaults = QUIET_DEFAULTS

    def __init__(self, *, loading=UNIAXIAL, stepping=None, cascade=None, minimiser=None,
                 stop=None, **flat):
        unknown = sorted(set(flat) - set(FLAT_FIELDS))
        if unknown:
            raise TypeError(f"StretchProtocol got unknown settings {unknown}; the flat ones "
                            f"are {sorted(FLAT_FIELDS)}")
        if isinstance(cascade, str):  # the flat keyword 'cascade' (the rule's name)
            flat["cascade"], cascade = cascade, None
        if isinstance(minimiser, str):
            flat["minimiser"], minimiser = minimiser, None
        parts = {"stepping": (stepping, Stepping, _STEPPING),
                 "cascade": (cascade, Cascade, _CASCADE), "stop": (stop, StopSettings, _STOP)}
        for name, (given, cls, fields) in parts.items():
            base = dict(vars(given)) if given is not None else {}
            base.update({fields[k]: v for k, v in flat.items() if k in fields})
            setattr(self, name, cls(**base) if base or given is None else given)
        own = {k: v for k, v in flat.items() if k in _MINIMISER}
        if minimiser is None or own:
            start = minimiser.flat() if minimiser is not None else {}
            minimiser = _minimiser_of({**start, **own})
        try:  # what a file saves must read back: the flat fields' ranges hold for parts too
            _check_flat(minimiser.flat())
        except NotFlatError:
            pass
        self.minimiser = minimiser
        self.loading = as_loading(flat.get("loading", loading))
        c = self.cascade
        if c.coarse_tol > 0 and not (c.minimiser == "fire" or self.minimiser.name == "fire"):
            raise ValueError("cascade_coarse_tol needs FIRE cascades (minimiser 'fire' or "
                             "cascade_minimiser 'fire')")
        if c.coarse_tol > 0 and not c.coarse_tol > self.fire.force_tol:
            raise ValueError(f"cascade_coarse_tol must exceed force_tol = "
                             f"{self.fire.force_tol}, got {c.coarse_tol}")
        if self.loading.clamps and self.minimiser.holds_factors:
            raise ValueError(f"loading {self.loading.name!r} holds nodes in place, which "
                             f"minimiser {self.minimiser.name!r} cannot; use minimiser 'fire'")

    def flat(self) -> dict:
        """The flat form (every flat field, `FLAT_FIELDS`); raises ``ValueError`` if the
        minimiser has settings it cannot hold.

        Examples:
            >>> f = StretchProtocol(minimiser="newton", factor="tensile").flat()
            >>> f["minimiser"], f["factor"], f["cascade"], f["loading"]
            ('newton', 'tensile', 'quasistatic', 'uniaxial')
        """
        out = {k: getattr(self.stepping, v) for k, v in _STEPPING.items()}
        out.update({k: getattr(self.cascade, v) for k, v in _CASCADE.items()})
        out.update({k: getattr(self.stop, v) for k, v in _STOP.items()})
        out.update({**NEWTON_FLAT_DEFAULTS, **self.minimiser.flat()})
        out["loading"] = self.loading.saved()
        return out

    def saved(self) -> dict:
        """What a file saves (`io.spec_dict`, which then leaves out the ``QUIET_DEFAULTS``):
        the flat form, without ``overdamped_scheme`` where the cascade rule is not the
        overdamped one (it has no scheme to use, and files from before the RKC default saved
        none, so their point ids stay). `from_saved` reads it back.

        Examples:
            >>> "overdamped_scheme" in StretchProtocol().saved()
            False
            >>> StretchProtocol.from_saved(StretchProtocol().saved()) == StretchProtocol()
            True
        """
        out = self.flat()
        if self.cascade.rule != "overdamped":
            del out["overdamped_scheme"]
        return out

    @classmethod
    def from_saved(cls, flat: dict) -> "StretchProtocol":
        """The protocol a file, sweep manifest or run record saved (`saved`), as it ran: an
        overdamped cascade saved without a scheme ran Heun (`saved_protocol`). What every
        reader of a saved protocol calls.

        Examples:
            >>> StretchProtocol.from_saved({"cascade": "overdamped"}).cascade.scheme
            'heun'
        """
        return cls(**saved_protocol(flat))

    def with_fire_step(self, step: str = "compiled", threads: int = 1) -> "StretchProtocol":
        """The same protocol with its FIRE relaxations run by ``step`` (`FireSettings.step`:
        ``"auto"``, the default; ``"xla"``; or ``"compiled"``, the C++ loop, 1.6x to 2.4x
        faster per step on a CPU at 128^2 to 320^2) on ``threads`` threads. Not a physics
        setting: ``flat()`` and ``saved()`` do not change; a run file records it beside them
        (``backend``) and a resumed run keeps it.

        Examples:
            >>> p = StretchProtocol().with_fire_step("compiled", threads=2)
            >>> p.minimiser.step, p.backend(), p.saved() == StretchProtocol().saved()
            ('compiled', {'fire_step': 'compiled', 'fire_threads': 2}, True)
            >>> StretchProtocol().backend("float32")     # the default, resolved: XLA there
            {'fire_step': 'xla', 'fire_threads': 1}
            >>> StretchProtocol(minimiser="newton").with_fire_step()
            Traceback (most recent call last):
            ...
            ValueError: with_fire_step: the minimiser is 'newton'; the compiled step is FIRE's
        """
        if not isinstance(self.minimiser, FireSettings):
            raise ValueError(f"with_fire_step: the minimiser is {self.minimiser.name!r}; the "
                             f"compiled step is FIRE's")
        return dataclasses.replace(self, minimiser=dataclasses.replace(
            self.minimiser, step=step, threads=threads))

    def backend(self, dtype=None) -> dict:
        """How (not what) the protocol's FIRE relaxations compute: ``fire_step`` (resolved
        for ``dtype`` where given: `minimise.fire.resolved_step`) and ``fire_threads``
        (`with_fire_step`)."""
        from ..minimise.fire import resolved_step

        fire = self.minimiser.fire
        step = fire.step if dtype is None else resolved_step(fire, dtype)
        return {"fire_step": step, "fire_threads": fire.threads}

    @property
    def fire(self) -> FireSettings:
        """The FIRE settings of FIRE relaxations the protocol runs besides its minimiser's (a
        hybrid cascade; the relaxations past a cascade's factor limit)."""
        return self.minimiser.fire

    def cascade_parts(self, dtype):
        """``(rule, minimiser, keyword arguments)`` of the cascade (`breaking.CASCADE_RULES`):
        the protocol's minimiser, or FIRE (``cascade.minimiser``; FIRE passes a Newton factor
        through untouched). A minimiser that holds factors goes on by FIRE after
        ``cascade.factor_limit`` factorisations: each is held to the end of the jitted event.
        """
        c = self.cascade
        extra = {}
        if c.rule == "overdamped":
            atol = jnp.where(c.atol > 0, c.atol, OVERDAMPED_SCHEMES[c.scheme]).astype(dtype)
            extra = dict(handoff=c.handoff, handoff_margin=c.handoff_margin, scheme=c.scheme,
                         atol=atol)
        relaxer = self.fire if c.minimiser == "fire" else self.minimiser
        if self.minimiser.holds_factors and c.minimiser == "same" and c.rule != "overdamped":
            extra = dict(fallback=self.fire, factor_limit=c.factor_limit)
        if c.coarse_tol > 0:
            extra = dict(coarse_tol=c.coarse_tol,
                         coarse_margin=jnp.asarray(c.coarse_margin, dtype))
        return CASCADE_RULES[c.rule], relaxer, extra

    def replace(self, **changes) -> "StretchProtocol":
        """A copy with some flat fields changed (checked like a new protocol).

        Examples:
            >>> StretchProtocol().replace(d_eps=2e-3).stepping.d_eps
            0.002
            >>> StretchProtocol().replace(cascade="overdamped").cascade.rule
            'overdamped'
        """
        if "cascade" in changes and isinstance(changes["cascade"], str):
            # the flat field "cascade" (the rule) shares its name with the part: go by flat,
            # keeping how FIRE runs (not a flat field)
            out = StretchProtocol(loading=self.loading, **{
                k: v for k, v in {**self.flat(), **changes}.items() if k != "loading"})
            if isinstance(self.minimiser, FireSettings) and out.minimiser.name == "fire":
                out = out.with_fire_step(self.minimiser.step, self.minimiser.threads)
            return out
        return StretchProtocol(loading=self.loading, stepping=self.stepping,
                               cascade=self.cascade, minimiser=self.minimiser, stop=self.stop,
                               **changes)


PRESETS = {
    "strict": {},
    "fast": {"root_method": "secant", "warm_start": "extrapolate", "max_skip": 50},
    "accurate": {"force_tol": 1e-8, "root_method": "secant", "warm_start": "extrapolate",
                 "locate": "every"},
    "newton": {"force_tol": 1e-8, "root_method": "secant", "warm_start": "extrapolate",
               "locate": "every", "minimiser": "newton", "max_skip": 50},
}
"""Named protocol settings (flat overrides of the strict defaults); see :func:`preset`. Speed
and error of each against the strict protocol: ``docs/stretch_speed.md``.

* ``strict``: the paper's protocol (``docs/model.md``).
* ``fast``: the strict tolerances with the three speed-ups that keep them (secant root
  finding, extrapolated warm starts, jumps of up to 50 steps over elastic stretches).
* ``accurate``: force tolerance 1e-8 with the secant and the warm start, every step relaxed
  (no jumps: a jump can land on the other branch where the network has two equilibria at one
  strain), every crossing located to ``root_tol`` (``locate="every"``).
* ``newton``: the accurate tolerances on the Newton minimiser, with jumps of up to 50 steps
  over elastic stretches, to the grid strain before the crossing that the exact strain tangent
  predicts.
"""


def preset(name: str = "strict", **overrides) -> StretchProtocol:
    """The protocol of a named preset (``PRESETS``), with any flat field overridden.

    Examples:
        >>> p = preset("fast", max_strain=1.0)
        >>> p.minimiser.force_tol, p.stepping.root_method, p.stepping.max_skip, p.stop.max_strain
        (1e-06, 'secant', 50, 1.0)
        >>> sorted(PRESETS)
        ['accurate', 'fast', 'newton', 'strict']
    """
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {name!r}")
    return StretchProtocol(**{**PRESETS[name], **overrides})


def check_precision(protocol: StretchProtocol, dtype) -> None:
    """Raise if ``root_tol`` is below the strain resolution of ``dtype`` at ``max_strain``
    (float32 resolves about 1e-7 in strain at eps ~ 1; a tighter bracket cannot close), or if
    the minimiser needs float64 (Newton: CHOLMOD is double precision) and ``dtype`` is not.

    Examples:
        >>> import jax.numpy as jnp
        >>> check_precision(StretchProtocol(root_tol=1e-5), jnp.float32)    # fine: returns None
        >>> check_precision(StretchProtocol(), jnp.float32)
        Traceback (most recent call last):
        ...
        ValueError: root_tol = 1e-08 is below the strain resolution of float32 ... >= 3e-06
    """
    m = protocol.minimiser
    if m.needs_float64 and jnp.dtype(dtype) != jnp.float64:
        raise ValueError(f"minimiser {m.name!r} needs float64 (CHOLMOD is double precision), "
                         f"got {jnp.dtype(dtype).name}; use minimiser 'fire'")
    max_strain, root_tol = protocol.stop.max_strain, protocol.stepping.root_tol
    resolution = 8 * float(jnp.finfo(dtype).eps) * max(1.0, max_strain)
    if root_tol < resolution:
        raise ValueError(f"root_tol = {root_tol:g} is below the strain resolution of "
                         f"{jnp.dtype(dtype).name} up to max_strain = {max_strain:g}; "
                         f"use root_tol >= {resolution:.1g}")
