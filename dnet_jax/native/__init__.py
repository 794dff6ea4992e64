"""Compiled kernels behind jax: C++ XLA FFI custom calls, built on first use.

One kernel so far, ``fire_relax.cc``: a whole FIRE relaxation of a spring network as one
compiled loop on the CPU (`dnet_jax.minimise.fire`, ``FireSettings(step="compiled")``). XLA
runs each FIRE step of the pure-jax loop as a dozen sweeps over the arrays (two gathers and
two scatter-adds for the forces, then jax-md's Verlet, norms and mixing); the custom call does
one sweep over the bonds and one over the nodes, which at ``N_M = 320**2`` makes the step
several times cheaper (docs/engine.md, "The compiled FIRE step").

The library is compiled with the system's C++ compiler (``$CXX``, else ``g++``, else ``c++``)
against the XLA FFI headers that jaxlib ships (``jax.ffi.include_dir()``), once per source and
compiler, into ``$DNET_JAX_CACHE`` (default ``~/.cache/dnet_jax``), and registered with XLA as
``dnet_fire_relax``. Where no compiler is found, :func:`available` is False and
:func:`library` raises :class:`NativeUnavailable` with the reason; nothing falls back silently.

Examples:
    >>> from dnet_jax import native
    >>> native.available() in (True, False)
    True
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

_SOURCE = Path(__file__).with_name("fire_relax.cc")
_TARGET = "dnet_fire_relax"
_FORCES = "dnet_spring_forces"
_FLAGS = ("-O3", "-std=c++17", "-shared", "-fPIC", "-ffp-contract=off", "-pthread")
"""No fused multiply-adds (``-ffp-contract=off``) and no ``-march=native``: the library gives the
same bits on every x86-64 machine, so a run resumed elsewhere continues bitwise."""

_state: dict = {}


class NativeUnavailable(RuntimeError):
    """The compiled kernels cannot be built or loaded here (the message says why)."""


def _compiler() -> str | None:
    for name in (os.environ.get("CXX"), "g++", "c++", "clang++"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def cache_dir() -> Path:
    """Where built libraries are kept: ``$DNET_JAX_CACHE``, else ``~/.cache/dnet_jax``, else
    (no writable home) a folder of the user's in the system's temporary directory."""
    if "DNET_JAX_CACHE" in os.environ:
        return Path(os.environ["DNET_JAX_CACHE"])
    home = Path.home() / ".cache" / "dnet_jax"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            return home
    except OSError:
        pass
    return Path(tempfile.gettempdir()) / f"dnet_jax-{os.getuid()}"


def _build() -> Path:
    import jax
    import jaxlib

    cxx = _compiler()
    if cxx is None:
        raise NativeUnavailable("no C++ compiler found ($CXX, g++, c++, clang++): the compiled "
                                "FIRE step needs one; use FireSettings(step='xla')")
    include = jax.ffi.include_dir()
    key = hashlib.sha256(b"\0".join([_SOURCE.read_bytes(), cxx.encode(), " ".join(_FLAGS).encode(),
                                     jaxlib.__version__.encode()])).hexdigest()[:16]
    out = cache_dir() / f"fire_relax_{key}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:  # atomic: build, then rename
        part = Path(tmp) / out.name
        cmd = [cxx, *_FLAGS, f"-I{include}", str(_SOURCE), "-o", str(part)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise NativeUnavailable(f"building {_SOURCE.name} failed ({' '.join(cmd)}):\n"
                                    f"{done.stderr[-2000:]}")
        os.replace(part, out)
    return out


def library() -> Path:
    """Build (once) and register the compiled kernels; returns the library's path.

    Raises:
        NativeUnavailable: no compiler, or the build failed (the compiler's message is in it).
    """
    if "path" not in _state:
        if "error" in _state:
            raise NativeUnavailable(_state["error"])
        try:
            path = _build()
        except NativeUnavailable as e:
            _state["error"] = str(e)
            raise
        import jax

        lib = ctypes.cdll.LoadLibrary(str(path))
        jax.ffi.register_ffi_target(_TARGET, jax.ffi.pycapsule(lib.DnetFireRelax),
                                    platform="cpu")
        jax.ffi.register_ffi_target(_FORCES, jax.ffi.pycapsule(lib.DnetSpringForces),
                                    platform="cpu")
        _state["lib"], _state["path"] = lib, path
    return _state["path"]


def available() -> bool:
    """Whether the compiled kernels build and load on this machine (builds them if needed)."""
    try:
        library()
    except NativeUnavailable:
        return False
    return True


def fire_relax(s0, box, bonds, images, k, l0, valid, mass, *, force_scale: float,
               dt_start: float, dt_max: float, n_min: int, f_inc: float, f_dec: float,
               alpha_start: float, f_alpha: float, tol: float, max_steps: int,
               threads: int = 1):
    """One FIRE relaxation in the compiled loop: ``(positions (n, 2), force (n, 2), steps)``.

    The arrays as `dnet_jax.minimise.fire.relax` builds them (float64; ``k`` zero for broken
    bonds). The FIRE constants are jax-md's after its float16 cast and the force scaling (see
    ``fire_relax.cc``). Works under ``jax.jit``; under ``jax.vmap`` it runs the batch one
    network after another.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np

    library()
    f64 = jnp.float64
    call = jax.ffi.ffi_call(
        _TARGET, (jax.ShapeDtypeStruct(s0.shape, f64), jax.ShapeDtypeStruct(s0.shape, f64),
                  jax.ShapeDtypeStruct((), jnp.int32)), vmap_method="sequential")
    return call(jnp.asarray(s0, f64), jnp.asarray(box, f64), jnp.linalg.inv(box).astype(f64),
                jnp.asarray(bonds, jnp.int32), jnp.asarray(images, f64), jnp.asarray(k, f64),
                jnp.asarray(l0, f64), jnp.asarray(valid, bool), jnp.asarray(mass, f64),
                force_scale=np.float64(force_scale), dt_start=np.float64(dt_start),
                dt_max=np.float64(dt_max), n_min=np.int64(n_min), f_inc=np.float64(f_inc),
                f_dec=np.float64(f_dec), alpha_start=np.float64(alpha_start),
                f_alpha=np.float64(f_alpha), tol=np.float64(tol),
                max_steps=np.int64(max_steps), threads=np.int64(threads))


def spring_forces(s, box, bonds, images, k, l0, valid, *, threads: int = 1):
    """The force pass of the compiled loop alone: real node forces ``(n, 2)``, equal to
    `dnet_jax.energy.spring_forces` to round-off (the benchmarks' compiled baseline).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import native, toy
        >>> from dnet_jax.energy import spring_constants, strained_box
        >>> from dnet_jax.network import bond_images
        >>> net = toy.one_bond()    # one bond along y, at rest
        >>> f = spring_forces(net.positions, strained_box(net.box, 0.1), net.bonds,
        ...                   bond_images(net), spring_constants(net), net.l0, net.node_valid)
        >>> (np.asarray(f) + 0.0).round(12).tolist()     # tension 0.1 pulls the nodes together
        [[0.0, 0.1], [0.0, -0.1]]
    """
    import jax
    import jax.numpy as jnp
    import numpy as np

    library()
    f64 = jnp.float64
    call = jax.ffi.ffi_call(_FORCES, jax.ShapeDtypeStruct(s.shape, f64),
                            vmap_method="sequential")
    return call(jnp.asarray(s, f64), jnp.asarray(box, f64), jnp.asarray(bonds, jnp.int32),
                jnp.asarray(images, f64), jnp.asarray(k, f64), jnp.asarray(l0, f64),
                jnp.asarray(valid, bool), threads=np.int64(threads))
