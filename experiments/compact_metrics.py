"""Shrink committed ``metrics.jsonl`` files as xz, keeping every float32 value.

The trainer's statistics are float32 values that ``json`` writes as Python floats of
17 significant digits (``0.9257221221923828``); the shortest repr that reads back as
the same float32 (``0.9257221``) holds the same number: read back and cast to float32
it is that float32 again (as a Python float it is the shorter decimal, not the
float32's exact binary value). Every other value (integers, strings, non-finite
floats, floats that are not float32 values) is kept as it is, and each rewritten
file is read back and compared row by row (same keys, same types, the same float32
values) before it replaces anything. The text is compressed with xz (``lzma``, preset
9 extreme): a 42-run GPU metrics file is 2.5 MB under gzip and 1.8 MB under xz, which
keeps ``docs/data`` small enough for the lent machine's 64 MiB copy of the working
tree. Read one back with ``lzma.open(path, "rt")`` (or `read_rows`).

    python -m experiments.compact_metrics docs/data/NEW/*/metrics.jsonl OLD.jsonl.gz

A ``.jsonl.xz`` is rewritten in place; a ``.jsonl.gz`` becomes a ``.jsonl.xz`` (the
``.gz`` removed once the new file reads back the same); a ``.jsonl`` gets a
``.jsonl.xz`` beside it (the plain file stays). Exit codes: 0 done; 2 bad input (a
missing file, a line that is not JSON), nothing written for that file or any after
it.
"""

from __future__ import annotations

import argparse
import gzip
import json
import lzma
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

GZIP_MAGIC = b"\x1f\x8b"
XZ_MAGIC = b"\xfd7zXZ\x00"


def _is_float32(x: Any) -> bool:
    return isinstance(x, float) and math.isfinite(x) and float(np.float32(x)) == x


def _value_text(x: Any) -> str:
    """JSON text of one value: a float32 value in its shortest float32 repr."""
    return str(np.float32(x)) if _is_float32(x) else json.dumps(x)


def compact_line(row: dict[str, Any]) -> str:
    """One metrics row as a JSON line, float32 values shortest."""
    items = (f"{json.dumps(k)}: {_value_text(v)}" for k, v in row.items())
    return "{" + ", ".join(items) + "}"


def _same(a: Any, b: Any) -> bool:
    """Whether ``b`` (read back) holds ``a``: the same float32 for a float32 value,
    equal (NaN to NaN) for anything else, of the same type."""
    if type(a) is not type(b):
        return False
    if _is_float32(a):
        return bool(np.float32(b) == np.float32(a))
    if isinstance(a, float) and math.isnan(a):
        return math.isnan(b)
    return a == b


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a metrics file: plain, gzip or xz, whatever its name says.

    Raises:
        ValueError: a line that is not JSON (naming the file and line).
    """
    with path.open("rb") as f:
        magic = f.read(6)
    if magic[:2] == GZIP_MAGIC:
        opener = gzip.open
    elif magic == XZ_MAGIC:
        opener = lzma.open
    else:
        opener = open
    with opener(path, "rt") as f:
        lines = f.read().splitlines()
    rows = []
    for i, line in enumerate(lines):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as err:
                raise ValueError(f"{path}:{i + 1}: not JSON ({err})") from err
    return rows


def _xz_name(path: Path) -> Path:
    """``metrics.jsonl[.gz|.xz]`` -> ``metrics.jsonl.xz``."""
    name = path.name.removesuffix(".gz").removesuffix(".xz")
    return path.with_name(name + ".xz")


def compact_file(path: Path) -> tuple[Path, int, int]:
    """Write ``path``'s rows compacted to its ``.xz`` (atomically, after checking that
    they read back the same; a ``.gz`` it replaces is removed). Returns (written
    file, bytes before, bytes after)."""
    rows = read_rows(path)
    out = _xz_name(path)
    tmp = out.with_name(out.name + ".part")
    with lzma.open(tmp, "wt", preset=9 | lzma.PRESET_EXTREME) as f:
        for row in rows:
            f.write(compact_line(row) + "\n")
    back = read_rows(tmp)
    for i, (a, b) in enumerate(zip(rows, back, strict=True)):
        if list(a) != list(b) or not all(_same(a[k], b[k]) for k in a):
            tmp.unlink()
            raise AssertionError(f"{path}: row {i + 1} does not read back the same")
    before = path.stat().st_size
    os.replace(tmp, out)
    if path.suffix == ".gz":
        path.unlink()
    return out, before, out.stat().st_size


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.compact_metrics", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "files", nargs="+", type=Path, help=".jsonl, .jsonl.gz or .jsonl.xz"
    )
    args = parser.parse_args(argv)
    missing = [str(p) for p in args.files if not p.is_file()]
    if missing:
        print(f"error: no such file: {', '.join(missing)}", file=sys.stderr)
        return 2
    for path in args.files:
        try:
            out, before, after = compact_file(path)
        except (ValueError, OSError, EOFError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print(f"{out}: {before} -> {after} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
