"""The sweep table, ``summary.csv``: one row per point, written atomically (`write_table`) and read
back with numbers, booleans and empty cells typed (`read_table`); `dnet_jax.sweep` writes it as
points finish and re-exports both.
"""

from __future__ import annotations

import csv

from ..io import atomic_path


def write_table(path: str, rows: list[dict]):
    """One CSV row per point (columns: the union of the rows' keys, first-seen order),
    written atomically.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "summary.csv")
        >>> write_table(path, [{"seed": 0, "eps_star": 1.8}, {"seed": 1, "f": float("nan")}])
        >>> open(path).read().splitlines()
        ['seed,eps_star,f', '0,1.8,', '1,,nan']
    """
    columns = []
    for r in rows:
        columns += [k for k in r if k not in columns and k != "traceback"]
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, columns, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: "" if r.get(k) is None else r.get(k) for k in columns})


#: the columns of a sweep table that :func:`read_table` keeps as text
TEXT_COLUMNS = ("point", "status", "error", "traceback")


def read_table(path: str) -> list[dict]:
    """The rows of a ``summary.csv``: numbers as ints or floats (``nan`` too), booleans as
    bools, empty cells as None, anything else as text. The text columns (:data:`TEXT_COLUMNS`:
    the point id, a hex digest that may be all digits, and the status and error) stay text.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "summary.csv")
        >>> write_table(path, [{"point": "079971292718", "seed": 0, "status": "done",
        ...                     "converged": True, "eps_star": 1.8}])
        >>> read_table(path)
        [{'point': '079971292718', 'seed': 0, 'status': 'done', 'converged': True, 'eps_star': 1.8}]
    """
    def value(key, text):
        if key in TEXT_COLUMNS:
            return text if text != "" else None
        if text == "":
            return None
        if text in ("True", "False"):
            return text == "True"
        for cast in (int, float):
            try:
                return cast(text)
            except ValueError:
                pass
        return text  # e.g. a version "0.1.0" or a spec's network name

    with open(path, newline="") as f:
        return [{k: value(k, v) for k, v in row.items()} for row in csv.DictReader(f)]
