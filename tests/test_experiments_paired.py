"""experiments/paired.py on hand-made runs.json rows."""

from __future__ import annotations

import json

import pytest

from experiments import paired


def _row(reward: str, label: str, seed: int, success: float, **extra) -> dict:
    return {"scenario": "hard", "reward": f"{reward} [{label}]", "seed": seed,
            "final_gate_success": success, "half_finish_iteration": 100 + seed,
            "tail_success_rate": 0.5, "tail_policy_std": 0.7, **extra}  # fmt: skip


ROWS = [
    *(_row("sugeno", "noise_final=1.0", s, 0.80) for s in range(1, 6)),
    *(_row("sugeno", "noise_final=0.25", s, 0.80 + 0.02 * s) for s in range(1, 6)),
    _row("mamdani", "noise_final=1.0", 1, 0.95),
    _row("mamdani", "noise_final=0.25", 1, 0.85),
]


def test_a_group_splits_back_into_formulation_and_variant():
    from fars_jax.ppo.evaluate import run_group, split_run_group

    swept = {"reward": "mamdani", "variant": 1, "variant_label": "vd=2.0,die=5.0"}
    assert split_run_group(run_group(swept)) == ("mamdani", "vd=2.0,die=5.0")
    assert split_run_group(run_group({"reward": "sugeno"})) == ("sugeno", "")


def test_sign_test_is_exact_and_two_sided():
    assert paired.sign_test(5, 0) == pytest.approx(2 / 32)
    assert paired.sign_test(0, 5) == paired.sign_test(5, 0)
    assert paired.sign_test(1, 1) == 1.0 and paired.sign_test(0, 0) == 1.0
    assert paired.sign_test(9, 1) == pytest.approx(2 * 11 / 1024)


def test_each_cell_is_paired_seed_by_seed_with_its_control():
    lines = paired.paired_table(ROWS, "noise_final=1.0").splitlines()
    body = lines[2:]
    # per formulation, the control's line first
    assert [line.split(" | ")[1:3] for line in body] == [
        ["mamdani", "noise_final=1.0"],
        ["mamdani", "noise_final=0.25"],
        ["sugeno", "noise_final=1.0"],
        ["sugeno", "noise_final=0.25"],
    ]
    assert "(control)" in body[0] and "| 0 / 1, -10.0, p = 1.00 |" in body[1]
    # sugeno: 82..90 against 80 in all five seeds, +6.0 points, p = 2/32
    assert "82.0, 84.0, 86.0, 88.0, 90.0 | **86.0** [82.0, 90.0] | 4 |" in body[3]
    assert "| 5 / 0, +6.0, p = 0.06 |" in body[3]
    assert "101, 102, 103, 104, 105 (103) | 50.0% | 0.700 |" in body[3]


def test_a_missing_control_or_other_seeds_are_refused():
    with pytest.raises(ValueError, match="its variants: 'noise_final=0.25', 'noise"):
        paired.paired_table(ROWS, "noise_final=1")
    with pytest.raises(ValueError, match="needs the same seeds"):
        paired.paired_table([*ROWS, _row("mamdani", "noise_final=0.25", 2, 0.9)],
                            "noise_final=1.0")  # fmt: skip


def test_the_cli_exits_2_without_runs_json_and_prints_the_table(tmp_path, capsys):
    assert paired.main([str(tmp_path), "--control", "noise_final=1.0"]) == 2
    assert "run python -m experiments.paper" in capsys.readouterr().err
    (tmp_path / "runs.json").write_text(json.dumps({"runs": ROWS}))
    assert paired.main([str(tmp_path), "--control", "x"]) == 2
    assert "is not a variant" in capsys.readouterr().err
    assert paired.main([str(tmp_path), "--control", "noise_final=1.0"]) == 0
    assert capsys.readouterr().out.count("\n") == 2 + 4


def test_against_pairs_each_cell_with_the_same_cell_of_another_folder():
    """--against: every cell beside itself in another folder's runs.json (the same
    runs at an earlier iteration), no control line."""
    later = [{**r, "final_gate_success": r["final_gate_success"] + 0.01} for r in ROWS]
    body = paired.paired_table(later, against=ROWS).splitlines()
    assert "vs --against:" in body[0] and "(control)" not in "\n".join(body)
    assert len(body) == 2 + 4
    # every seed of every cell one point higher
    assert "| 1 / 0, +1.0, p = 1.00 |" in body[2]
    assert "| 5 / 0, +1.0, p = 0.06 |" in body[5]
    with pytest.raises(ValueError, match=r"is not a cell of the --against folder"):
        paired.paired_table(later, against=ROWS[:5])
    with pytest.raises(ValueError, match="either a control cell or"):
        paired.paired_table(later, "noise_final=1.0", against=ROWS)


def test_the_cli_against_another_folder(tmp_path, capsys):
    earlier, later = tmp_path / "400", tmp_path / "800"
    later.mkdir()
    (later / "runs.json").write_text(json.dumps({"runs": ROWS}))
    assert paired.main([str(later), "--against", str(earlier)]) == 2
    assert f"{earlier / 'runs.json'} not found" in capsys.readouterr().err
    earlier.mkdir()
    (earlier / "runs.json").write_text(json.dumps({"runs": ROWS}))
    assert paired.main([str(later), "--against", str(earlier)]) == 0
    assert "| 0 / 0, +0.0, p = 1.00 |" in capsys.readouterr().out
    with pytest.raises(SystemExit):  # --control and --against exclude each other
        paired.main([str(later), "--against", str(earlier), "--control", "x"])
