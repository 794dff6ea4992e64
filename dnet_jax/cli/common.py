"""What every ``dnet`` subcommand shares: the usage error (one line, exit 2), number parsers
that name their option, JAX set-up, JSON output, reading inputs, writing figures atomically,
and the check of an output path made before any work."""

from __future__ import annotations

import argparse
import json
import math
import os


# The names of scenes.stretch.PRESETS (not imported here, so that --help stays fast).
PRESET_NAMES = ("strict", "fast", "accurate", "newton")


class UsageError(Exception):
    """Bad user input: reported in one line, exit status 2.

    Examples:
        >>> from dnet_jax.cli import main
        >>> main(["stretch", "--d-eps", "-1"])       # one line on standard error, status 2
        2
    """


def _float(name):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}")
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        return v
    return parse


def _int(name):
    def parse(text):
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}")
    return parse


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def _setup_jax():
    import jax
    jax.config.update("jax_enable_x64", True)


def _jsonable(x):
    """NaN and infinities become null: strict JSON has no such numbers."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _emit(args, obj: dict, text_lines: list[str]):
    if args.json:
        print(json.dumps(_jsonable(obj), default=float))
    else:
        print("\n".join(text_lines))


def _read(path):
    from ..io import NetworkFileError, read_any
    try:
        return read_any(path)
    except NetworkFileError as e:
        raise UsageError(str(e))


def _save(ax, path):
    import matplotlib.pyplot as plt

    from ..io import atomic_path
    with atomic_path(path) as tmp:
        ax.figure.savefig(tmp, dpi=120, bbox_inches="tight", format=os.path.splitext(path)[1][1:])
    plt.close(ax.figure)


def _check_output(path: str, name: str = "-o/--output"):
    """An output file's directory must exist and be writable (checked before any work)."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{name}: the directory {folder!r} of {path!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{name}: the directory {folder!r} of {path!r} is not writable")
    if os.path.isdir(path):
        raise UsageError(f"{name}: {path!r} is a directory, not a file")
