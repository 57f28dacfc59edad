"""fars-fuzzy surface: JSON contract, CSV/PNG output, exit codes."""

import csv
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fars_jax.fuzzy import cli, vd_reward, vd_spec


def _run(argv, capsys):
    try:
        rc = cli.main(argv)
    except SystemExit as e:
        rc = e.code
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize("method", ["mamdani", "sugeno"])
def test_json_shape_and_values(method, capsys):
    rc, out, _ = _run(
        ["surface", "--method", method, "--grid", "5", "--format", "json"], capsys
    )
    assert rc == 0
    data = json.loads(out)
    assert list(data) == ["method", "distance", "speed", "reward", "system"]
    assert data["method"] == method
    assert len(data["distance"]) == len(data["speed"]) == 5
    r = np.asarray(data["reward"])
    assert r.shape == (5, 5)  # rows: distance, columns: speed
    d, v = np.asarray(data["distance"]), np.asarray(data["speed"])
    np.testing.assert_allclose(r, vd_reward(d[:, None], v[None, :], method), atol=1e-7)
    system = data["system"]
    assert list(system) == [
        "inputs",
        "output",
        "rules",
        "and",
        "implication",
        "aggregation",
        "defuzzify",
    ]
    assert system == vd_spec(method)
    assert [i["name"] for i in system["inputs"]] == ["distance", "speed"]
    for inp in system["inputs"]:
        assert set(inp) == {"name", "scale", "universe", "terms"}
        for t in inp["terms"].values():
            assert set(t) == {"mf", "params"}
    if method == "mamdani":
        assert set(system["output"]) == {"universe", "resolution", "terms"}
        assert all(
            set(t) == {"mf", "params"} for t in system["output"]["terms"].values()
        )
    else:
        assert set(system["output"]) == {"terms"}
        assert all(set(t) == {"constant"} for t in system["output"]["terms"].values())
    for rule in system["rules"]:
        assert set(rule) == {"if", "then", "weight"}
    # The documented mapping: physical x -> clip(x / scale, universe).
    assert d[-1] == system["inputs"][0]["scale"] * system["inputs"][0]["universe"][1]


def test_csv_and_files(tmp_path, capsys):
    out = tmp_path / "s.csv"
    rc, _, _ = _run(
        [
            "surface",
            "--method",
            "sugeno",
            "--grid",
            "3",
            "--format",
            "csv",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert rc == 0
    rows = list(csv.reader(io.StringIO(out.read_text())))
    assert rows[0] == ["distance_m", "speed_mps", "reward"]
    assert len(rows) == 1 + 9
    d, v, r = (float(x) for x in rows[2])
    assert r == pytest.approx(float(vd_reward(d, v, "sugeno")), abs=1e-7)
    js = tmp_path / "s.json"
    rc, stdout, _ = _run(
        [
            "surface",
            "--method",
            "mamdani",
            "--grid",
            "2",
            "--format",
            "json",
            "--out",
            str(js),
        ],
        capsys,
    )
    assert rc == 0 and stdout == ""
    assert json.loads(js.read_text())["method"] == "mamdani"


def test_png(tmp_path, capsys, monkeypatch):
    png = tmp_path / "m.png"
    argv = ["surface", "--method", "mamdani", "--grid", "4", "--format", "png"]
    rc, _, _ = _run([*argv, "--out", str(png)], capsys)
    assert rc == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    monkeypatch.chdir(tmp_path)  # without --out: ./vd_<method>.png
    rc, _, _ = _run(argv, capsys)
    assert rc == 0 and (tmp_path / "vd_mamdani.png").exists()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (
            ["surface", "--method", "fuzzy", "--grid", "5", "--format", "json"],
            "mamdani",
        ),
        (["surface", "--method", "sugeno", "--grid", "1", "--format", "json"], ">= 2"),
        (["surface", "--method", "sugeno", "--grid", "x", "--format", "json"], ">= 2"),
        (["surface", "--method", "sugeno", "--grid", "3", "--format", "xml"], "png"),
        (["plot"], "surface"),
        ([], "surface"),
    ],
)
def test_bad_args_exit_2_one_line(argv, needle, capsys):
    rc, out, err = _run(argv, capsys)
    assert rc == 2
    assert out == ""
    assert err.count("\n") == 1 and needle in err


def test_unwritable_path_exits_2(tmp_path, capsys):
    for path in (tmp_path / "missing" / "x.json", tmp_path):
        rc, _, err = _run(
            [
                "surface",
                "--method",
                "mamdani",
                "--grid",
                "3",
                "--format",
                "json",
                "--out",
                str(path),
            ],
            capsys,
        )
        assert rc == 2 and err.count("\n") == 1 and "--out" in err
    if os.geteuid() != 0:  # root can write anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        rc, _, _ = _run(
            [
                "surface",
                "--method",
                "mamdani",
                "--grid",
                "3",
                "--format",
                "json",
                "--out",
                str(ro / "x"),
            ],
            capsys,
        )
        assert rc == 2


def test_module_entry_point_subprocess():
    # The console script is fars_jax.fuzzy.cli:main; `python -m` runs the same.
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "fars_jax.fuzzy.cli",
            "surface",
            "--method",
            "nope",
            "--grid",
            "3",
            "--format",
            "json",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
        timeout=120,
    )
    assert proc.returncode == 2
    assert "choose from" in proc.stderr and "sugeno" in proc.stderr
