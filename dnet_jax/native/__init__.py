"""Compiled kernels behind jax: C++ XLA FFI custom calls, built on first use.

``fire_relax.cc`` holds two CPU kernels: a whole FIRE relaxation of a spring network as one
compiled loop (``dnet_fire_relax``: `dnet_jax.minimise.compiled`, the default FIRE step on
CPUs in float64) and its force pass alone (``dnet_spring_forces``: the benchmarks' floor and
the tests' check). XLA runs each FIRE step of the pure-jax loop as a dozen sweeps over the
arrays (two gathers and two scatter-adds for the forces, then jax-md's Verlet, norms and
mixing); the custom call does one sweep over the bonds and one over the nodes, 2.4x cheaper
at ``N_M = 320**2`` (docs/paper_size.md).

The library is compiled with the system's C++ compiler (``$CXX``, else ``g++``, else ``c++``)
against the XLA FFI headers that jaxlib ships (``jax.ffi.include_dir()``), once per source and
compiler, into ``$DNET_JAX_CACHE`` (default ``~/.cache/dnet_jax``), and both targets are
registered with XLA. Where it cannot build (no compiler, a failed build), :func:`available` is
False, :func:`reason` says why and :func:`library` raises :class:`NativeUnavailable`; the
default FIRE step then runs jax-md's (`minimise.fire.resolved_step`), and ``dnet stretch``
says so in one line.

Examples:
    >>> from dnet_jax import native
    >>> native.available() in (True, False)
    True
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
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
    (no writable home) a private folder (mode 700, the user's own) in the system's temporary
    directory; a shared folder that another user could write to is refused
    (`NativeUnavailable`), since the library found there is loaded and run."""
    if "DNET_JAX_CACHE" in os.environ:
        return Path(os.environ["DNET_JAX_CACHE"])
    home = Path.home() / ".cache" / "dnet_jax"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            return home
    except OSError:
        pass
    private = Path(tempfile.gettempdir()) / f"dnet_jax-{os.getuid()}"
    private.mkdir(mode=0o700, exist_ok=True)
    info = private.stat()
    if info.st_uid != os.getuid() or info.st_mode & 0o022:
        raise NativeUnavailable(f"{private} belongs to another user or is writable by others; "
                                f"set DNET_JAX_CACHE to a folder of your own")
    return private


def _build() -> Path:
    import jax
    import jaxlib

    cxx = _compiler()
    if cxx is None:
        raise NativeUnavailable("no C++ compiler found ($CXX, g++, c++, clang++): the compiled "
                                "FIRE step needs one; use FireSettings(step='xla')")
    include = jax.ffi.include_dir()
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True).stdout
    key = hashlib.sha256(b"\0".join(x.encode() if isinstance(x, str) else x for x in (
        _SOURCE.read_bytes(), cxx, version, " ".join(_FLAGS), jaxlib.__version__,
        platform.machine()))).hexdigest()[:16]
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


def reason() -> str:
    """Why the compiled kernels cannot run here: the first line of the build's error, or ``""``
    when they can (builds them if needed).

    Examples:
        >>> from dnet_jax import native
        >>> native.reason() == "" or not native.available()
        True
    """
    try:
        library()
    except NativeUnavailable as e:
        return str(e).splitlines()[0]
    return ""


def fire_relax(s0, box, bonds, images, k, l0, valid, mass, *, force_scale: float,
               dt_start: float, dt_max: float, n_min: int, f_inc: float, f_dec: float,
               alpha_start: float, f_alpha: float, tol: float, max_steps: int,
               threads: int = 1):
    """One FIRE relaxation in the compiled loop: ``(positions (n, 2), force (n, 2), steps ())``.

    Args:
        s0: fractional start positions, ``(n, 2)``.
        box: the box, ``(2, 2)`` (real = box @ fractional; lengths in sacrificial bond lengths).
        bonds: node pairs ``(b, 2)``, int32, each in ``[0, n)``; images: each bond's fixed
            image ``(b, 2)`` (whole cells, `network.bond_images`).
        k: spring constants ``mu / l0`` ``(b,)``, zero for broken or padding bonds; l0: rest
            lengths ``(b,)``.
        valid: ``(n,)`` boolean, the nodes that move (padding, clamped or held nodes do not).
        mass: the FIRE node mass, a scalar (`minimise.fire.stability_mass`).
        force_scale, dt_start, dt_max, n_min, f_inc, f_dec, alpha_start, f_alpha: jax-md's FIRE
            constants after its float16 cast and the force scaling
            (`minimise.compiled.jax_md_constant`).
        tol: stop below this rms force over the valid nodes (the physical force); max_steps:
            then stop, ``converged`` false in the caller's result.
        threads: threads of the bond sweep, 1 to 64.

    The returned force is the physical one, zero at nodes that do not move. Works under
    ``jax.jit``; under ``jax.vmap`` it runs the batch one network after another. A bad array
    size or a bond index out of range raises before any memory is touched.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.energy import spring_constants, strained_box
        >>> from dnet_jax.network import bond_images
        >>> net = toy.one_bond()    # one bond along y, at rest
        >>> s, f, steps = fire_relax(
        ...     net.positions, strained_box(net.box, 0.1), net.bonds, bond_images(net),
        ...     spring_constants(net), net.l0, net.node_valid, 1.0, force_scale=1e6,
        ...     dt_start=1e-4, dt_max=4e-4, n_min=5, f_inc=1.1, f_dec=0.5, alpha_start=0.1,
        ...     f_alpha=0.99, tol=1e-10, max_steps=10_000)
        >>> float(np.linalg.norm(np.asarray(f))) < 2e-10, int(steps) > 0   # relaxed to tol
        (True, True)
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
