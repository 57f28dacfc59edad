"""experiments.compare pools separately trained run folders into the protocol's
figures and table (hand-made artifacts in the documented formats)."""

import json

import pytest
from test_experiments_figures import eval_json, metrics_row, write_jsonl

from experiments import compare


def run_folder(root, name, scenario, reward, seed, per_gate=None, episodes=100):
    """A fars-train-shaped folder: config.json, metrics.jsonl, optional eval.json."""
    d = root / name
    d.mkdir()
    (d / "config.json").write_text(json.dumps({"scenario": scenario}))
    rows = [
        metrics_row(i, seed, reward, gates_passed=min(i, 6) * 1.0, **{"reward/gate": i})
        for i in range(1, 31)
    ]
    write_jsonl(d / "metrics.jsonl", rows)
    if per_gate is not None:
        ev = eval_json(scenario, {(seed, reward): per_gate})
        ev["episodes"] = episodes
        (d / "eval.json").write_text(json.dumps(ev))
    return d


def test_pools_runs_by_scenario_into_figures_and_table(tmp_path, capsys):
    a = run_folder(tmp_path, "a", "easy", "nonfuzzy", 0, [1.0] * 5 + [0.9])
    b = run_folder(tmp_path, "b", "easy", "mamdani", 0, [1.0] * 6, episodes=50)
    c = run_folder(tmp_path, "c", "hard", "sugeno", 3)  # not evaluated
    out = tmp_path / "out"
    assert compare.main([str(a), str(b), str(c), "--out", str(out)]) == 0
    for name in (
        "training_curves_easy.png",
        "training_curves_hard.png",
        "per_gate_easy.png",
        "speed_and_spread.png",
        "table.md",
    ):
        assert (out / name).stat().st_size > 0, name
    assert not (out / "per_gate_hard.png").exists()
    rows = json.loads((out / "table.json").read_text())["rows"]
    by = {(r["scenario"], r["formulation"]): r for r in rows}
    assert set(by) == {("easy", "nonfuzzy"), ("easy", "mamdani"), ("hard", "sugeno")}
    assert by["easy", "nonfuzzy"]["final_gate_success"]["mean"] == pytest.approx(0.9)
    assert by["easy", "mamdani"]["final_gate_success"]["mean"] == pytest.approx(1.0)
    assert by["easy", "mamdani"]["episodes"] == "mixed"  # 100 and 50 episodes pooled
    assert by["hard", "sugeno"]["final_gate_success"] is None
    assert by["hard", "sugeno"]["convergence_iteration"] is not None
    assert "| easy | mamdani |" in capsys.readouterr().out
    runs = json.loads((out / "runs.json").read_text())["runs"]
    assert [(r["scenario"], r["reward"]) for r in runs] == [
        ("easy", "nonfuzzy"),
        ("easy", "mamdani"),
    ]  # the unevaluated hard run has no outcome


def test_bad_folders_exit_2_naming_the_problem(tmp_path, capsys):
    a = run_folder(tmp_path, "a", "easy", "nonfuzzy", 0)
    twin = run_folder(tmp_path, "twin", "easy", "nonfuzzy", 0)
    out = str(tmp_path / "out")
    assert compare.main([str(a), str(twin), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "nonfuzzy/seed 0" in err and "twin" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert compare.main([str(empty), "--out", out]) == 2
    assert "no config.json" in capsys.readouterr().err
    (empty / "config.json").write_text(json.dumps({"scenario": "moon"}))
    (empty / "metrics.jsonl").write_text("")
    assert compare.main([str(empty), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "'moon'" in err and "'easy', 'medium', 'hard'" in err
