"""experiments.screen's choice: the ranking rule fixed in advance (the worst run's
final-gate success, then the mean; excluded variants never chosen) and the flags
that train the chosen variant, each field with the flag that can set it."""

from __future__ import annotations

import pytest

from experiments import screen
from fars_jax.env.racing import parse_env_overrides
from fars_jax.ppo.config import PPOConfig, parse_overrides
from fars_jax.ppo.run import SweepSpec, parse_sweep


def _run(label: str, success: float) -> dict:
    return {"variant_label": label, "final_gate_success": success}


def test_ranking_by_the_worst_run_then_the_mean_and_exclusions_last():
    result = {
        "runs": [
            _run("vd=0", 0.9),
            _run("vd=0", 0.1),  # best mean, worst minimum
            _run("vd=5", 0.4),
            _run("vd=5", 0.4),
            _run("vd=9", 0.45),
            _run("vd=9", 0.5),
        ]
    }
    ranking = screen.rank_variants(result, exclude=["vd=9"])
    assert [r["variant_label"] for r in ranking] == ["vd=5", "vd=0", "vd=9"]
    assert ranking[0]["min"] == 0.4 and ranking[1]["mean"] == pytest.approx(0.5)
    assert ranking[-1]["excluded"] and ranking[0]["runs"] == 2


def test_chosen_flags_set_each_field_the_way_it_can_be_set():
    spec = SweepSpec(
        "hard",
        ("mamdani",),
        (5,),
        PPOConfig(),
        {"contacts": "analytic", "vd": 1.0},
        sweep=parse_sweep(["rules=paper,monotone", "vd=0,5", "entropy_cost=0.01,0.02"]),
    )
    values = screen.chosen_values(spec, "rules=monotone,vd=5.0,entropy_cost=0.02")
    flags = screen.choice_flags(spec.env_overrides, values)
    assert flags == [
        "--env contacts=analytic",  # the folder's own override
        "--sweep rules=monotone",  # a rule table: only a sweep sets it
        "--env vd=5.0",  # the swept value replaces the folder's vd=1.0
        "--set entropy_cost=0.02",  # a PPO scalar
    ]
    # every flag parses where experiments.paper / fars-train will pass it
    kinds: dict[str, list[str]] = {"--env": [], "--set": [], "--sweep": []}
    for flag in flags:
        kind, item = flag.split(" ", 1)
        kinds[kind].append(item)
    assert parse_env_overrides(kinds["--env"]) == {"contacts": "analytic", "vd": 5.0}
    assert parse_overrides(kinds["--set"]) == {"entropy_cost": 0.02}
    assert parse_sweep(kinds["--sweep"]) == {"rules": ("monotone",)}
    with pytest.raises(ValueError, match="no variant"):
        screen.chosen_values(spec, "rules=other")


def test_a_screen_refuses_to_choose_a_scenario(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        screen.main(["--out", str(tmp_path / "s"), "--sweep", "scenario=easy,hard"])
    assert err.value.code == 2
    assert "the scenario is not a setting to choose" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
