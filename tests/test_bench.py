"""The benchmark runs end to end at a tiny size and reports consistent figures."""

import json

import pytest

from fars_jax import bench, trace_summary


def test_bench_tiny_reports_every_section(tmp_path, capsys):
    out = tmp_path / "bench.json"
    bench.main(
        [
            "--num-envs", "4", "--horizon", "2", "--ppo-runs", "2",
            "--iterations", "1", "--repeats", "1", "--out", str(out),
            "--profile", str(tmp_path / "prof"),
        ]
    )  # fmt: skip
    r = json.loads(out.read_text())
    assert r["meta"]["num_envs"] == 4 and r["meta"]["backend"] == "cpu"
    ratio = r["env_step"]["env_steps_per_s"] / r["mjx_step"]["env_steps_per_s"]
    assert abs(r["ratio_env_to_mjx"] - ratio) < 1e-9 and ratio > 0
    analytic = r["env_step_analytic"]["env_steps_per_s"]
    assert r["ratio_analytic_to_mjx_contacts"] == pytest.approx(
        analytic / r["env_step"]["env_steps_per_s"]
    )
    assert r["ratio_drone_model_to_full"] == pytest.approx(
        analytic / r["env_step_analytic_full"]["env_steps_per_s"]
    )
    p = r["ppo_2_runs"]  # --ppo-runs: only the counts asked for
    assert p["iteration_s"] > 0 and p["runs"] == 2 and "ppo_1_runs" not in r
    # 2 runs x 4 envs x 2 steps per iteration
    assert abs(p["end_to_end_env_steps_per_s"] * p["iteration_s"] - 16) < 1e-6
    captured = capsys.readouterr()
    # progress lines as each section finishes, then the table
    assert captured.err.count("bench: PPO") == 1
    assert "ratio env.step / mjx.step" in captured.out
    # --profile traced one chunk; the summary finds the XLA kernels of the CPU trace
    assert trace_summary.main([str(tmp_path / "prof"), "--top", "3"]) == 0
    summary = capsys.readouterr().out
    assert "perfetto_trace.json.gz" in summary and "kernels, mean" in summary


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
    assert "'gpu'" in msg and "step,fuzzy,ppo,rate" in msg
    for bad in ("0,45", "many"):
        with pytest.raises(SystemExit) as err:
            bench.main(["--sections", "ppo", "--ppo-runs", bad])
        assert err.value.code == 2
        assert "expected run counts >= 1, e.g. 1,45" in capsys.readouterr().err


def test_bench_rate_section_times_both_control_rates(tmp_path, capsys):
    out = tmp_path / "bench.json"
    bench.main(
        [
            "--num-envs", "4", "--horizon", "2", "--runs", "1", "--iterations", "1",
            "--repeats", "1", "--sections", "rate", "--out", str(out),
        ]
    )  # fmt: skip
    r = json.loads(out.read_text())
    assert set(r) == {"meta", "rate"}  # not the ppo section's programs
    rate = r["rate"]
    one, two = rate["decimation_1"], rate["decimation_2"]
    assert (one["control_hz"], two["control_hz"]) == pytest.approx((100.0, 50.0))
    # 1 run x 4 envs x 2 decisions, 0.01 s or 0.02 s each
    assert one["seconds_flown_per_iteration"] == pytest.approx(0.08)
    assert two["seconds_flown_per_iteration"] == pytest.approx(0.16)
    ratio = two["iteration_s"] / one["iteration_s"]
    assert rate["ratio_iteration_2_to_1"] == pytest.approx(ratio)
    assert rate["ratio_second_flown_2_to_1"] == pytest.approx(ratio / 2)
    captured = capsys.readouterr()
    assert captured.err.count("bench: rate:") == 1
    assert "decimation 2 ( 50 Hz)" in captured.out and "a second flown" in captured.out


def test_bench_profile_needs_the_ppo_section(capsys):
    with pytest.raises(SystemExit) as err:
        bench.main(["--sections", "step", "--profile", "/tmp/never"])
    assert err.value.code == 2
    assert "add ppo to --sections" in capsys.readouterr().err


def test_trace_summary_busy_time_and_ranking():
    gpu, host = 1, 2
    events = [
        {
            "ph": "M",
            "pid": gpu,
            "name": "process_name",
            "args": {"name": "/device:GPU:0"},
        },
        {"ph": "M", "pid": host, "name": "process_name", "args": {"name": "/host:CPU"}},
        # two overlapping kernels (0-10, 5-15) and one after a gap (20-22)
        {"ph": "X", "pid": gpu, "ts": 0.0, "dur": 10.0, "name": "fusion.1"},
        {"ph": "X", "pid": gpu, "ts": 5.0, "dur": 10.0, "name": "fusion.2"},
        {"ph": "X", "pid": gpu, "ts": 20.0, "dur": 2.0, "name": "fusion.1"},
        {"ph": "X", "pid": host, "ts": 0.0, "dur": 100.0, "name": "python"},
    ]
    (row,) = trace_summary.summarize(events, top=5)  # the host is not a device
    assert row["process"] == "/device:GPU:0" and row["kernels"] == 3
    assert row["span_us"] == 22.0 and row["busy_us"] == 17.0
    assert row["top"] == [("fusion.1", 12.0, 2), ("fusion.2", 10.0, 1)]
    assert "busy 0.02 ms (77%)" in trace_summary.format_summary([row])


def test_trace_summary_missing_trace_exits_2(tmp_path, capsys):
    assert trace_summary.main([str(tmp_path)]) == 2
    assert "no perfetto_trace.json.gz" in capsys.readouterr().err
