"""Figures, convergence rule and table of experiments/figures.py on hand-made artifacts.

The artifacts follow docs/ARCHITECTURE.md (metrics.jsonl rows, eval.json) and are
written to disk and read back with the module's readers, so a format drift shows here.
"""

import json

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from experiments import figures as fg
from experiments.paper_numbers import FORMULATIONS, NUM_GATES, SCENARIOS
from fars_jax.env.rewards import REWARD_PREFIX, REWARD_TERMS

METRIC_KEYS = (
    *(REWARD_PREFIX + t for t in REWARD_TERMS),
    "episode_return",
    "gates_passed",
    "episode_length",
    "success_rate",
    "loss/policy",
    "loss/value",
    "loss/entropy",
    "kl",
    "learning_rate",
    "env_steps_per_s",
)


def metrics_row(iteration, seed, reward, **values):
    """One metrics.jsonl row with every documented key (0.0 unless given)."""
    row = {"iteration": iteration, "env_steps": 1024 * (iteration + 1)}
    row.update(seed=seed, reward=reward)
    row.update(dict.fromkeys(METRIC_KEYS, 0.0))
    row.update(values)
    return row


def write_jsonl(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def eval_json(scenario, per_gate):
    """eval.json from {(seed, reward): per-gate list}, with the formulation summary."""
    runs = []
    for (seed, reward), rates in per_gate.items():
        runs.append(
            {
                "seed": seed,
                "reward": reward,
                "per_gate_success": list(rates),
                "final_gate_success": rates[-1],
                "mean_gates_passed": float(sum(rates)),
                "collision_rate": 1.0 - rates[-1],
                # no lap, no lap time (evaluate.py writes None)
                "mean_lap_time": 9.0 + seed / 10 if rates[-1] > 0 else None,
            }
        )
    formulations = {}
    for f in {r["reward"] for r in runs}:
        vals = [r["final_gate_success"] for r in runs if r["reward"] == f]
        formulations[f] = {
            "final_gate_success": {
                "mean": sum(vals) / len(vals),
                "min": min(vals),
                "max": max(vals),
            }
        }
    return {
        "scenario": scenario,
        "episodes": 100,
        "runs": runs,
        "formulations": formulations,
    }


def by_gid(ax, prefix):
    return [
        a
        for a in [*ax.lines, *ax.collections]
        if (a.get_gid() or "").startswith(prefix)
    ]


# ---------------------------------------------------------------- training curves


def hand_metrics():
    """mamdani: 3 seeds with known gate rewards; sugeno: 2 seeds; a duplicate row."""
    gate = {5: [0.0, 1.0, 2.0], 8: [2.0, 3.0, 4.0], 16: [1.0, 1.0, 3.0]}
    rows = []
    for seed, values in gate.items():
        for it, v in enumerate(values):
            rows.append(
                metrics_row(
                    it,
                    seed,
                    "mamdani",
                    **{"reward/gate": v, "reward/total": 2 * v, "reward/final": -v},
                )
            )
    # A resumed run rewrote iteration 2 of seed 16: the last row wins.
    rows.append(
        metrics_row(2, 16, "mamdani", **{"reward/gate": 9.0, "reward/total": 18.0})
    )
    for seed in (5, 8):
        for it in range(4):  # iteration 3 only for seed 5 below: dropped (not common)
            if it == 3 and seed == 8:
                continue
            rows.append(metrics_row(it, seed, "sugeno", **{"reward/gate": 0.5}))
    return rows


def test_training_curves_mean_line_and_min_max_band(tmp_path):
    rows = fg.read_metrics(write_jsonl(tmp_path / "metrics.jsonl", hand_metrics()))
    fig = fg.training_curves({"easy": rows})
    axes = fig.get_axes()
    assert len(axes) == len(fg.CURVE_KEYS)
    assert [ax.get_title() for ax in axes] == [
        f"easy: {title}" for _, title in fg.CURVE_KEYS
    ]
    gate_ax = axes[0]
    for ax in axes:  # one mean line and one band per formulation in every panel
        for f in ("mamdani", "sugeno"):
            assert len(by_gid(ax, f"mean:{f}")) == 1
            assert len(by_gid(ax, f"band:{f}")) == 1
        assert not by_gid(ax, "mean:nonfuzzy")

    (line,) = by_gid(gate_ax, "mean:mamdani")
    np.testing.assert_array_equal(line.get_xdata(), [0, 1, 2])
    np.testing.assert_allclose(line.get_ydata(), [1.0, 5 / 3, 5.0])
    assert line.get_linewidth() > 2
    assert to_rgba(line.get_color()) == to_rgba(fg.PALETTE["mamdani"])

    (band,) = by_gid(gate_ax, "band:mamdani")
    verts = band.get_paths()[0].vertices
    lo, hi = [0.0, 1.0, 2.0], [2.0, 3.0, 9.0]
    for x, low, high in zip([0, 1, 2], lo, hi, strict=True):
        ys = set(np.round(verts[np.isclose(verts[:, 0], x), 1], 9))
        assert ys == {low, high}, (x, ys)
    assert to_rgba(band.get_facecolor()[0])[:3] == to_rgba(fg.PALETTE["mamdani"])[:3]

    (sugeno,) = by_gid(gate_ax, "mean:sugeno")
    np.testing.assert_array_equal(sugeno.get_xdata(), [0, 1, 2])  # common only

    (total,) = by_gid(axes[2], "mean:mamdani")
    np.testing.assert_allclose(total.get_ydata(), [2.0, 10 / 3, 10.0])
    fg.save_figure(fig, tmp_path / "f" / "curves.png")
    assert (tmp_path / "f" / "curves.png").stat().st_size > 1000


def test_training_curves_one_row_per_scenario_same_colours():
    rows = {
        s: [metrics_row(i, 5, f) for i in range(3) for f in FORMULATIONS]
        for s in ("hard", "easy")
    }
    fig = fg.training_curves(rows)
    axes = fig.get_axes()
    assert len(axes) == 2 * len(fg.CURVE_KEYS)
    assert axes[0].get_title().startswith("easy")  # paper order, not dict order
    assert axes[3].get_title().startswith("hard")
    for ax in axes:
        for f in FORMULATIONS:
            (line,) = by_gid(ax, f"mean:{f}")
            assert to_rgba(line.get_color()) == to_rgba(fg.PALETTE[f])
    assert len(set(fg.PALETTE.values())) == len(FORMULATIONS)


def test_seed_curves_shapes_and_truncated_last_line(tmp_path):
    path = write_jsonl(tmp_path / "m.jsonl", hand_metrics())
    with path.open("a") as fh:
        fh.write('{"iteration": 9, "se')  # killed mid-write
    rows = fg.read_metrics(path)
    it, values, seeds = fg.seed_curves(rows, "reward/gate", "mamdani")
    assert seeds == [5, 8, 16] and values.shape == (3, 3)
    it, values, seeds = fg.seed_curves(rows, "reward/gate", "nonfuzzy")
    assert it.size == 0 and seeds == []
    (tmp_path / "bad.jsonl").write_text('{"a": 1}\nnot json\n{"b": 2}\n')
    with pytest.raises(ValueError, match="bad.jsonl:2"):
        fg.read_metrics(tmp_path / "bad.jsonl")


# ---------------------------------------------------------------- per-gate success


def test_per_gate_success_markers_mean_and_vertical_min_max(tmp_path):
    per_gate = {
        (5, "mamdani"): [1.0, 0.9, 0.8],
        (8, "mamdani"): [0.8, 0.7, 0.2],
        (16, "mamdani"): [0.9, 0.8, 0.5],
        (5, "nonfuzzy"): [0.5, 0.5, 0.5],
        (8, "nonfuzzy"): [0.7, 0.3, 0.1],
    }
    path = tmp_path / "eval.json"
    path.write_text(json.dumps(eval_json("easy", per_gate)))
    fig = fg.per_gate_success({"easy": fg.read_eval(path)})
    (ax,) = fig.get_axes()
    (m,) = by_gid(ax, "mean:mamdani")
    (n,) = by_gid(ax, "mean:nonfuzzy")
    np.testing.assert_allclose(m.get_ydata(), [0.9, 0.8, 0.5])
    np.testing.assert_allclose(n.get_ydata(), [0.6, 0.4, 0.3])
    assert m.get_linestyle() == "None" and m.get_marker() == "o"
    # Offsets: nonfuzzy left of mamdani, both around the gate index 1..3.
    np.testing.assert_allclose(np.round(m.get_xdata()), [1, 2, 3])
    assert np.all(n.get_xdata() < m.get_xdata())
    (rng,) = by_gid(ax, "range:mamdani")
    segs = rng.get_segments()
    np.testing.assert_allclose([s[:, 1].min() for s in segs], [0.8, 0.7, 0.2])
    np.testing.assert_allclose([s[:, 1].max() for s in segs], [1.0, 0.9, 0.8])
    np.testing.assert_allclose([s[0, 0] for s in segs], m.get_xdata())
    assert list(ax.get_xticks()) == [1, 2, 3]
    assert not by_gid(ax, "mean:sugeno")


def test_per_gate_success_one_panel_per_scenario():
    evals = {
        s: eval_json(s, {(5, f): [0.5] * NUM_GATES[s] for f in FORMULATIONS})
        for s in SCENARIOS
    }
    fig = fg.per_gate_success(evals)
    axes = fig.get_axes()
    assert [ax.get_title().split(":")[0] for ax in axes] == list(SCENARIOS)
    for ax, s in zip(axes, SCENARIOS, strict=True):
        for f in FORMULATIONS:
            (line,) = by_gid(ax, f"mean:{f}")
            assert len(line.get_xdata()) == NUM_GATES[s]
            assert to_rgba(line.get_color()) == to_rgba(fg.PALETTE[f])


# ---------------------------------------------------------------- convergence rule


def test_smooth_shrinks_window_at_the_ends():
    np.testing.assert_allclose(fg.smooth([0.0, 0.0, 3.0], 1), [0.0, 1.0, 1.5])
    np.testing.assert_allclose(fg.smooth([1.0, 2.0], 0), [1.0, 2.0])


def test_convergence_iteration_step_curve_known_answer():
    values = np.where(np.arange(60) < 20, 0.0, 6.0)
    assert fg.convergence_iteration(np.arange(60), values, half_window=0) == 20
    # Smoothed (h = 5): point i averages [i-5, i+5]; i = 24 still holds one 0
    # (6 * 10/11 = 5.45, outside 6 +- 0.3); i = 25 is the first all-6 window.
    assert fg.convergence_iteration(np.arange(60), values) == 25
    # Iterations are reported as given (1-based here), not as indices.
    assert fg.convergence_iteration(np.arange(1, 61), values) == 26


def test_convergence_iteration_must_stay_in_band():
    values = [0.0, 6.0, 6.0, 0.0, 6.0, 6.0, 6.0]
    assert fg.convergence_iteration(range(7), values, half_window=0) == 4
    # Within 5%: 5.8 is inside 6 +- 0.3, 5.6 is not.
    assert fg.convergence_iteration(range(4), [5.6, 5.8, 6.2, 6.0], half_window=0) == 1
    assert fg.convergence_iteration(range(3), [6.0, 6.1, 6.0], half_window=0) == 0
    assert fg.convergence_iteration(range(3), [0.0, 0.0, 0.0]) is None
    assert fg.convergence_iteration([], []) is None


def test_gates_convergence_uses_seed_mean():
    rows = []
    for it in range(10):
        rows.append(metrics_row(it, 5, "sugeno", gates_passed=6.0 if it >= 3 else 0))
        rows.append(metrics_row(it, 8, "sugeno", gates_passed=6.0 if it >= 6 else 0))
    # Seed mean: 0, 0, 0, 3, 3, 3, 6, ... -> converged at 6 without smoothing.
    assert fg.gates_convergence(rows, "sugeno", half_window=0) == 6
    assert fg.gates_convergence(rows, "mamdani") is None


# ---------------------------------------------------------------- table


def full_study():
    evals, metrics = {}, {}
    for s in SCENARIOS:
        g = NUM_GATES[s]
        per_gate = {}
        rows = []
        for k, f in enumerate(FORMULATIONS):
            for j, seed in enumerate((5, 8, 16)):
                final = 0.90 + 0.02 * k + 0.01 * j * (k + 1)
                per_gate[(seed, f)] = [1.0] * (g - 1) + [final]
                for it in range(30):
                    gp = g * min(1.0, it / (10 + 5 * k))
                    rows.append(metrics_row(it, seed, f, gates_passed=gp))
        evals[s] = eval_json(s, per_gate)
        metrics[s] = rows
    return evals, metrics


def test_results_table_every_cell_and_paper_numbers(tmp_path):
    evals, metrics = full_study()
    table = fg.results_table(evals, metrics)
    for s in SCENARIOS:
        for f in FORMULATIONS:
            assert f"| {s} | {f} | 3 |" in table
    lines = [ln for ln in table.splitlines() if ln.startswith("| ")]
    assert len(lines) == 1 + len(SCENARIOS) * len(FORMULATIONS)
    easy_mamdani = next(ln for ln in lines if ln.startswith("| easy | mamdani"))
    # final = 0.92, 0.94, 0.96 over seeds: mean 94.0 [92.0, 96.0]; paper: > 95%.
    assert "94.0 [92.0, 96.0]" in easy_mamdani
    assert "> 95%" in easy_mamdani and "~50" in easy_mamdani
    assert "| no |" in easy_mamdani
    assert "> 90%" in next(ln for ln in lines if ln.startswith("| medium | sugeno"))
    assert "~60" in next(ln for ln in lines if ln.startswith("| medium | nonfuzzy"))
    hard = {
        f: next(ln for ln in lines if ln.startswith(f"| hard | {f}"))
        for f in FORMULATIONS
    }
    assert "> 90%, lowest variance" in hard["mamdani"] and "~100" in hard["mamdani"]
    assert "~100" in hard["sugeno"] and "~150" in hard["nonfuzzy"]
    assert "n/s" in hard["nonfuzzy"]
    # Lowest std over seeds: nonfuzzy (spread 0.02 vs 0.04, 0.06) is starred.
    assert " *" in hard["nonfuzzy"] and " *" not in hard["mamdani"]
    # lap times 9.5, 9.8, 10.6 s for seeds 5, 8, 16
    assert "| 9.97 [9.50, 10.60] |" in easy_mamdani

    rows = fg.results_rows(evals, metrics)
    row = next(
        r for r in rows if (r["scenario"], r["formulation"]) == ("easy", "mamdani")
    )
    assert row["convergence_iteration"] == fg.gates_convergence(
        metrics["easy"], "mamdani"
    )
    assert row["convergence_iteration"] is not None
    assert f"{row['convergence_iteration']} (of 29)" in easy_mamdani
    assert row["num_gates"] == 6 and row["seeds"] == [5, 8, 16]
    assert row["meets_paper_success"] is False
    assert row["final_gate_success"]["min"] == pytest.approx(0.92)
    assert row["mean_lap_time"]["max"] == pytest.approx(10.6)
    json.dumps(rows)  # table.json is written from these rows


def test_results_table_partial_artifacts():
    evals, metrics = full_study()
    table = fg.results_table({"easy": evals["easy"]}, {"hard": metrics["hard"]})
    easy = next(ln for ln in table.splitlines() if ln.startswith("| easy | sugeno"))
    hard = next(ln for ln in table.splitlines() if ln.startswith("| hard | sugeno"))
    assert easy.count("n/a") == 1  # no metrics: convergence only
    assert "n/a" in hard and "| - |" in hard  # no eval: success, std, gates
    # no seed finished a lap: no lap time, the rest of the row as before
    for run in evals["easy"]["runs"]:
        if run["reward"] == "sugeno":
            run["mean_lap_time"] = None
    table = fg.results_table({"easy": evals["easy"]}, {})
    header = table.splitlines()[0].split(" | ")
    easy = next(ln for ln in table.splitlines() if ln.startswith("| easy | sugeno"))
    assert easy.split(" | ")[header.index("Lap time (s)")] == "-"


# ---------------------------------------------------------------- trajectories


def hand_trajectory():
    """Two tracks, 3 gates, 6 steps. Track 0 passes 2 gates and lives; track 1 is
    alive for 3 steps, passing 1 gate (steps from its death on hold garbage)."""
    T = 6
    pos = np.zeros((2, T, 3))
    pos[:, :, 0] = np.arange(T)
    pos[1, :, 1] = 1.0
    alive = np.ones((2, T), bool)
    alive[1, 3:] = False
    passed = np.array([[0, 0, 1, 1, 2, 2], [0, 1, 1, 2, 3, 3]])
    gate_pos = np.array([[[1.0, 0, 1], [3.0, 0, 1], [6.0, 0, 1]]] * 2)
    gate_yaw = np.zeros((2, 3))
    gate_yaw[0, 2] = np.pi / 2
    return {
        "pos": pos,
        "alive": alive,
        "gates_passed": passed,
        "gate_pos": gate_pos,
        "gate_yaw": gate_yaw,
        "gate_radius": 0.5,
        "num_gates": 3,
    }


def gate_status(ax):
    gates = sorted(by_gid(ax, "gate:"), key=lambda a: int(a.get_gid().split(":")[1]))
    return [(g.get_gid().split(":")[2], to_rgba(g.get_color())) for g in gates]


def test_trajectory_plot_gate_colours_and_path(tmp_path):
    fig = fg.trajectory_plot(hand_trajectory())
    axes = [ax for ax in fig.get_axes() if ax.get_visible()]
    assert len(axes) == 2
    green, yellow, red = (to_rgba(fg.GATE_COLORS[k]) for k in fg.GATE_COLORS)
    # Hues as named: green dominant; yellow red+green, little blue; red dominant.
    assert green[1] > max(green[0], green[2])
    assert min(yellow[:2]) > 0.75 and yellow[2] < 0.2
    assert red[0] > max(red[1], red[2])
    assert gate_status(axes[0]) == [
        ("passed", green),
        ("passed", green),
        ("active", yellow),
    ]
    assert gate_status(axes[1]) == [
        ("passed", green),
        ("active", yellow),
        ("pending", red),
    ]
    assert axes[0].get_title() == "track 1: 2/3 gates"
    assert axes[1].get_title() == "track 2: 1/3 gates"

    (path,) = by_gid(axes[1], "path")
    assert path.get_linestyle() == ":"
    np.testing.assert_array_equal(path.get_xdata(), [0, 1, 2])  # alive steps only
    # Gate opening perpendicular to the normal (cos yaw, sin yaw), width 2 r.
    (g0,) = by_gid(axes[0], "gate:0:")
    np.testing.assert_allclose(g0.get_xdata(), [1.0, 1.0])
    np.testing.assert_allclose(sorted(g0.get_ydata()), [-0.5, 0.5])
    (g2,) = by_gid(axes[0], "gate:2:")
    np.testing.assert_allclose(sorted(g2.get_xdata()), [5.5, 6.5], atol=1e-12)
    np.testing.assert_allclose(g2.get_ydata(), [0.0, 0.0], atol=1e-12)
    fg.save_figure(fig, tmp_path / "traj.png")
    assert (tmp_path / "traj.png").stat().st_size > 1000


def test_trajectory_plot_all_passed_has_no_active_gate():
    traj = hand_trajectory()
    traj["gates_passed"][0, -1] = 3
    fig = fg.trajectory_plot(traj)
    statuses = [s for s, _ in gate_status(fig.get_axes()[0])]
    assert statuses == ["passed"] * 3
    # 5 tracks: two rows of four panels, three hidden.
    many = {
        k: (np.concatenate([v] * 3)[:5] if np.ndim(v) else v) for k, v in traj.items()
    }
    fig = fg.trajectory_plot(many)
    assert sum(ax.get_visible() for ax in fig.get_axes()) == 5


def test_sweep_variants_become_their_own_groups(tmp_path):
    """A sweep folder: metrics rows and eval runs are relabelled by their group, so
    every figure and table pools seeds per formulation and variant."""
    runs = [
        {"reward": "mamdani", "seed": s, "variant": v, "variant_label": f"vd={vd}"}
        for v, vd in enumerate((2.0, 5.0))
        for s in (1, 2)
    ]
    (tmp_path / "config.json").write_text(json.dumps({"runs": runs}))
    rows = [metrics_row(1, r["seed"], "mamdani", variant=r["variant"]) for r in runs]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    got = fg.read_metrics(tmp_path / "metrics.jsonl")
    assert fg.formulations_in(got) == ["mamdani [vd=2.0]", "mamdani [vd=5.0]"]
    it, values, seeds = fg.seed_curves(got, "reward/gate", "mamdani [vd=5.0]")
    assert seeds == [1, 2]
    ev = {"runs": [{**r, "group": f"mamdani [{r['variant_label']}]"} for r in runs]}
    (tmp_path / "eval.json").write_text(json.dumps(ev))
    names = {r["reward"] for r in fg.read_eval(tmp_path / "eval.json")["runs"]}
    assert names == {"mamdani [vd=2.0]", "mamdani [vd=5.0]"}
    colors = {fg.color_of(n, sorted(names)) for n in names}
    assert len(colors) == 2


def _run_row(scenario, reward, seed, half, success):
    return {
        "scenario": scenario,
        "reward": reward,
        "seed": seed,
        "half_finish_iteration": half,
        "final_gate_success": success,
    }


def test_speed_and_spread_one_dot_per_run_never_at_the_budget():
    rows = [
        _run_row("hard", "nonfuzzy", 5, 120, 0.9),
        _run_row("hard", "nonfuzzy", 8, 240, 0.8),
        _run_row("hard", "mamdani", 5, None, 0.5),
        _run_row("hard", "mamdani", 8, 300, 0.7),
        _run_row("easy", "sugeno", 5, 50, 1.0),
    ]
    fig = fg.speed_and_spread(rows, {"hard": 400, "easy": 200})
    axes = fig.axes
    assert len(axes) == 4  # easy row, hard row (the paper's order), two panels each
    assert axes[0].get_title().startswith("easy:")
    left, right = axes[2], axes[3]
    (half,) = by_gid(left, "half:nonfuzzy")
    assert sorted(half.get_xdata()) == [120, 240]
    (never,) = by_gid(left, "never:mamdani")
    assert list(never.get_xdata()) == [400]  # the run that never got there
    (reached,) = by_gid(left, "half:mamdani")
    assert list(reached.get_xdata()) == [300]
    (seeds,) = by_gid(right, "seeds:mamdani")
    assert sorted(seeds.get_xdata()) == pytest.approx([50.0, 70.0])
    (bar,) = [b for b in right.patches if b.get_gid() == "mean:mamdani"]
    assert bar.get_width() == pytest.approx(60.0)  # the mean over seeds, in %
    assert not by_gid(left, "never:nonfuzzy")
    # the formulations named once, on the left panel, in the same rows
    assert [t.get_text() for t in left.get_yticklabels()] == ["nonfuzzy", "mamdani"]
    assert [t.get_text() for t in right.get_yticklabels()] == ["", ""]
    # without budgets the line sits at the latest iteration any run reached
    fig = fg.speed_and_spread(rows[:4])
    (never,) = by_gid(fig.axes[0], "never:mamdani")
    assert list(never.get_xdata()) == [300]


def test_iteration_budgets_is_the_last_logged_iteration():
    metrics = {"easy": [{"iteration": 3}, {"iteration": 7}], "hard": []}
    assert fg.iteration_budgets(metrics) == {"easy": 7}
