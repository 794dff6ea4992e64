"""Fuzzing the readers and the command line: every case ends in success or a clean error.

* HDF5 networks: every field of a stored network mutated (missing, another dtype, another
  shape, empty, NaN, inf, negative, huge): `io.load_network` returns a network that passes
  `network.validate` or raises `io.NetworkFileError`.
* BinV2 files: seeded random byte flips, truncations and appended bytes: `io.read_binv2`
  returns a valid network or raises `io.NetworkFileError`.
* Run files: every dataset of a finished run file mutated the same way, and its schema and
  protocol attributes: `run.load_run` succeeds or raises `runfile.RunFileError`, and
  `runfile.run_status` always answers.
* The command line: seeded random argument lists built from each subcommand's own options
  and a vocabulary of bad and good values and paths. The library calls that would do the work
  are replaced by a sentinel, so a case ends in exit 2 (a clean error), exit 0, or reaching
  the work with every input accepted; never another exception, and never a half-written file.

Each test asserts how many cases it tried (the closing note of issue 12 reports them).
"""

import random
import shutil

import h5py
import numpy as np
import pytest

from dnet_jax import io, network
from dnet_jax.records import run
from dnet_jax.records import runfile
from dnet_jax.cli import build_parser, main

from conftest import NETWORK_FILES
from test_runfile import PROTO

# mutated values (complex, huge) warn on their way to being refused
pytestmark = [pytest.mark.filterwarnings("ignore::RuntimeWarning"),
              pytest.mark.filterwarnings("ignore::numpy.exceptions.ComplexWarning")]


def _mutations(v):
    """(name, new value or None for 'delete') for one array."""
    out = [("missing", None), ("strings", np.array([b"x"] * max(v.size, 1))),
           ("complex", np.asarray(v).astype(complex)), ("extra axis", np.asarray(v)[..., None])]
    if v.ndim and v.shape[0] > 1:
        out += [("short", v[:-1]), ("empty", v[:0])]
    if v.size == 0:
        return out
    if v.dtype.kind == "f":
        for name, x in (("nan", np.nan), ("inf", np.inf), ("negative", -1.0), ("huge", 1e308)):
            w = v.copy()
            w.flat[0] = x
            out.append((name, w))
    elif v.dtype.kind in "iu":
        for name, x in (("negative", -1), ("huge", 2**31 - 1)):
            w = v.astype(np.int64)
            w.flat[0] = x
            out.append((name, w))
    elif v.dtype.kind == "b":
        out.append(("as integers", v.astype(np.int8) * 2))
    return out


def _replace(group, name, value):
    del group[name]
    if value is not None:
        group[name] = value


def _refused(read, path) -> bool:
    """Whether ``read(path)`` refused the file (a `NetworkFileError` naming it); a network it
    returns must be valid."""
    try:
        net = read(str(path))
    except io.NetworkFileError as e:
        assert str(path) in str(e)
        return True
    network.validate(net)
    return False


def test_fuzzed_hdf5_networks(tmp_path):
    src = tmp_path / "src.h5"
    shutil.copy(NETWORK_FILES["double"], src)
    with h5py.File(src, "r") as f:
        fields = {k: f["network"][k][()] for k in io._FIELDS}
    cases = refused = 0
    for field, value in fields.items():
        for name, new in _mutations(np.asarray(value)):
            path = tmp_path / f"{field}_{name.replace(' ', '_')}.h5"
            shutil.copy(src, path)
            with h5py.File(path, "a") as f:
                _replace(f["network"], field, new)
            cases += 1
            refused += _refused(lambda p: io.load_network(p)[0], path)
    print("hdf5 networks", cases, "refused", refused)
    assert cases >= 100 and refused >= cases - 10, (cases, refused)


def test_fuzzed_binv2(tmp_path, double_net):
    good = tmp_path / "good.bin"
    io.write_binv2(str(good), double_net)
    raw = good.read_bytes()
    rng = random.Random(0)
    cases = refused = 0
    path = tmp_path / "bad.bin"
    for k in range(300):
        data = bytearray(raw)
        mode = k % 3
        if mode == 0:  # flip 1 to 8 bytes anywhere
            for _ in range(rng.randint(1, 8)):
                data[rng.randrange(len(data))] ^= rng.randrange(1, 256)
        elif mode == 1:
            data = data[:rng.randrange(len(data))]
        else:
            data += bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
        path.write_bytes(bytes(data))
        cases += 1
        refused += _refused(io.read_binv2, path)
    print("binv2", cases, "refused", refused)
    assert cases == 300 and refused >= 200, refused  # truncations and appends all refused


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    """A finished run file of the test network (a short stretch: the run-file tests' compiled
    event, its strain limit is traced)."""
    from dnet_jax.scenes import StretchProtocol

    path = tmp_path_factory.mktemp("run") / "run.h5"
    net, _ = io.load_network(NETWORK_FILES["double"])
    runfile.stretch_to_file(net, StretchProtocol(**{**PROTO, "max_strain": 0.05}), str(path))
    return path


def test_fuzzed_run_files(run_file, tmp_path):
    with h5py.File(run_file, "r") as f:
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        values = {n: f[n][()] for n in names}
    cases = refused = 0
    for n, value in values.items():
        for name, new in _mutations(np.asarray(value)):
            path = tmp_path / "bad.h5"
            shutil.copy(run_file, path)
            with h5py.File(path, "a") as f:
                parent, leaf = n.rsplit("/", 1) if "/" in n else ("/", n)
                _replace(f[parent], leaf, new)
            cases += 1
            assert runfile.run_status(str(path)) in ("done", "partial", "todo")
            try:
                run.load_run(str(path))
            except runfile.RunFileError as e:
                refused += 1
                assert str(path) in str(e)
    for attr, value in (("schema", "dnet_jax.run/0"), ("protocol", "{not json"),
                        ("protocol", "[]")):
        path = tmp_path / "bad.h5"
        shutil.copy(run_file, path)
        with h5py.File(path, "a") as f:
            f["run"].attrs[attr] = value
        cases += 1
        with pytest.raises(runfile.RunFileError):
            run.load_run(str(path))
    print("run files", cases, "refused", refused)
    assert cases >= 300 and refused >= 100, (cases, refused)


class _Reached(Exception):
    """The command accepted every input and reached the work."""


def _vocabulary(tmp_path, run_file):
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    (tmp_path / "adir").mkdir()
    values = ["0", "-1", "1", "3", "0.5", "400", "1e-3", "1e400", "nan", "inf", "-inf", "abc",
              "", "2-1", "0-3", "0,2", "x-y", "fire", "newton", "every", "quasistatic",
              "double", "single-s", "triple", "float32", "local", "tcp://nowhere:1"]
    paths = [NETWORK_FILES["double"], str(run_file), str(junk), str(tmp_path / "adir"),
             str(tmp_path / "missing.h5"), str(tmp_path / "o.h5"), str(tmp_path / "o.png"),
             str(tmp_path / "o.bin"), str(tmp_path / "o.txt"), str(tmp_path / "nodir" / "o.h5"),
             str(tmp_path / "sweepdir")]
    return values, paths


def test_fuzzed_command_lines(tmp_path, run_file, monkeypatch):
    from dnet_jax import generate, plot, response, sweep
    from dnet_jax.response import propagator

    def reached(*a, **k):
        raise _Reached

    for module, name in ((runfile, "stretch_to_file"), (runfile, "resume_file"),
                         (generate, "build"), (sweep, "run_sweep"),
                         (propagator, "propagator"), (response, "modulus_report"),
                         (response, "equilibrate"), (io, "write_any"), (io, "save_network"),
                         (plot, "network"), (plot, "run_figures")):
        monkeypatch.setattr(module, name, reached)
    parser = build_parser()
    subs = next(a for a in parser._actions if a.dest == "command").choices
    options = {name: [s for a in p._actions for s in a.option_strings if s not in ("-h", "--help")]
               for name, p in subs.items()}
    values, paths = _vocabulary(tmp_path, run_file)
    rng = random.Random(1)
    outcomes = {0: 0, 2: 0, "work": 0}
    for _ in range(400):
        cmd = rng.choice(sorted(subs))
        argv = [cmd]
        if rng.random() < 0.8:
            argv.append(rng.choice(paths))  # the positional (an input, or junk)
        for _ in range(rng.randint(0, 5)):
            argv.append(rng.choice(options[cmd]))
            argv += [rng.choice(values + paths) for _ in range(rng.choice((0, 1, 1, 2)))]
        if rng.random() < 0.5:
            argv += ["-o", rng.choice(paths)]
        try:
            rc = main(argv)
        except _Reached:
            outcomes["work"] += 1
        else:
            assert rc in (0, 2), (argv, rc)
            outcomes[rc] += 1
        assert not list(tmp_path.rglob(".tmp-*")), argv  # no half-written file
    print("command lines", outcomes)
    assert sum(outcomes.values()) == 400 and outcomes[2] > 100, outcomes
