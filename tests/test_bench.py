"""The benchmark runs end to end at a tiny size and reports consistent figures."""

import json

import pytest

from fars_jax import bench


def test_bench_tiny_reports_every_section(tmp_path, capsys):
    out = tmp_path / "bench.json"
    bench.main(
        [
            "--num-envs", "4", "--horizon", "2", "--runs", "1",
            "--iterations", "1", "--repeats", "1", "--out", str(out),
        ]
    )  # fmt: skip
    r = json.loads(out.read_text())
    assert r["meta"]["num_envs"] == 4 and r["meta"]["backend"] == "cpu"
    ratio = r["env_step"]["env_steps_per_s"] / r["mjx_step"]["env_steps_per_s"]
    assert abs(r["ratio_env_to_mjx"] - ratio) < 1e-9 and ratio > 0
    p = r["ppo_1_runs"]
    assert p["iteration_s"] > 0 and p["runs"] == 1
    # 4 envs x 2 steps per iteration
    assert abs(p["end_to_end_env_steps_per_s"] * p["iteration_s"] - 8) < 1e-6
    captured = capsys.readouterr()
    # progress lines as each section finishes, then the table
    assert captured.err.count("bench: PPO") == 1
    assert "ratio env.step / mjx.step" in captured.out


def test_bench_sections_subset_and_bad_name(tmp_path, capsys):
    out = tmp_path / "bench.json"
    bench.main(
        [
            "--num-envs", "4", "--horizon", "2", "--repeats", "1",
            "--sections", "fuzzy", "--out", str(out),
        ]
    )  # fmt: skip
    r = json.loads(out.read_text())
    assert set(r) == {"meta", "fuzzy_mamdani", "fuzzy_sugeno"}
    assert r["fuzzy_sugeno"]["s_per_call"] > 0
    assert "fuzzy r_vd sugeno" in capsys.readouterr().out
    with pytest.raises(SystemExit) as err:
        bench.main(["--sections", "step,gpu"])
    assert err.value.code == 2
    msg = capsys.readouterr().err
    assert "'gpu'" in msg and "step,fuzzy,ppo" in msg
