"""experiments.compact_metrics rewrites metrics files smaller without changing a
value: float32 statistics in their shortest repr, everything else as it was."""

from __future__ import annotations

import gzip
import json
import lzma
import math

import numpy as np

from experiments.compact_metrics import compact_line, main, read_rows


def _rows():
    rng = np.random.default_rng(0)
    for i in range(50):
        yield {
            "iteration": i + 1, "reward": "mamdani", "seed": 5,
            "kl": float(np.float32(rng.lognormal(-5, 2))),  # float32 values
            "episodes": float(np.float32(2181.0)), "tiny": float(np.float32(1e-30)),
            "not_f32": 0.1, "nan": math.nan, "flag": True,
        }  # fmt: skip


def _read(path):
    with lzma.open(path, "rt") as f:
        return [json.loads(x) for x in f.read().splitlines()]


def _same(a, b):
    assert list(a) == list(b)
    for k in a:
        assert type(a[k]) is type(b[k]), k
        if k == "nan":
            assert math.isnan(a[k]) and math.isnan(b[k])
        elif k in ("kl", "tiny"):  # the same float32, a shorter decimal
            assert np.float32(b[k]) == np.float32(a[k]) and len(repr(b[k])) < 17, k
        else:
            assert a[k] == b[k], k


def test_compacted_metrics_read_back_the_same_and_smaller(tmp_path, capsys):
    plain = tmp_path / "metrics.jsonl"
    rows = list(_rows())
    plain.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert main([str(plain)]) == 0
    packed = tmp_path / "metrics.jsonl.xz"
    assert plain.exists()  # a plain file stays beside its .xz
    for a, b in zip(rows, _read(packed), strict=True):
        _same(a, b)
    for a, b, c in zip(rows, read_rows(packed), read_rows(plain), strict=True):
        _same(a, b)  # read_rows opens xz, gzip (below) and plain text alike
        assert c["kl"] == a["kl"] and c["iteration"] == a["iteration"]
    assert '"episodes": 2181.0' in compact_line(rows[0])
    assert '"not_f32": 0.1' in compact_line(rows[0])  # float64 kept as it is
    assert len(compact_line(rows[0])) < len(json.dumps(rows[0]))
    # an old-style .gz (17-digit floats) becomes a smaller .xz, the .gz removed
    old = tmp_path / "old" / "metrics.jsonl.gz"
    old.parent.mkdir()
    with gzip.open(old, "wt") as f:
        f.write("".join(json.dumps(r) + "\n" for r in rows))
    before = old.stat().st_size
    assert main([str(old)]) == 0
    new = old.with_name("metrics.jsonl.xz")
    assert not old.exists() and new.stat().st_size < before
    for a, b in zip(rows, _read(new), strict=True):
        _same(a, b)
    with gzip.open(old, "wt") as f:
        f.write("".join(json.dumps(r) + "\n" for r in rows))
    assert [r["kl"] for r in read_rows(old)] == [r["kl"] for r in rows]
    old.unlink()
    assert main([str(new)]) == 0  # an .xz again: in place, the same rows
    assert [p.name for p in new.parent.iterdir()] == ["metrics.jsonl.xz"]
    for a, b in zip(rows, _read(new), strict=True):
        _same(a, b)
    assert "bytes" in capsys.readouterr().out


def test_bad_input_exits_2_and_leaves_the_file(tmp_path, capsys):
    assert main([str(tmp_path / "none.jsonl.gz")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "metrics.jsonl.gz"
    with gzip.open(bad, "wt") as f:
        f.write('{"iteration": 1}\n{"iteration": \n{"iteration": 3}\n')
    data = bad.read_bytes()
    assert main([str(bad)]) == 2
    assert "metrics.jsonl.gz:2: not JSON" in capsys.readouterr().err
    assert bad.read_bytes() == data and sorted(p.name for p in tmp_path.iterdir()) == [
        "metrics.jsonl.gz"]  # fmt: skip
