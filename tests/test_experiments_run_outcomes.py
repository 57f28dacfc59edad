"""experiments/run_outcomes.py on hand-made eval.json and metrics.jsonl artifacts."""

import json

import pytest

from experiments import figures as fg
from experiments import run_outcomes as ro


def run(reward, seed, final, gates, collisions, lap=None):
    return {
        "seed": seed,
        "reward": reward,
        "per_gate_success": [final] * 6,
        "final_gate_success": final,
        "mean_gates_passed": gates,
        "collision_rate": collisions,
        "mean_lap_time": lap,
    }


@pytest.mark.parametrize(
    ("final", "gates", "collisions", "outcome"),
    [
        (0.99, 5.99, 0.01, "races"),
        (0.50, 4.00, 0.40, "races"),  # the bar is inclusive
        (0.0, 0.0, 0.0, "parked"),
        (0.0, 0.09, 0.04, "parked"),
        (0.0, 0.0, 0.05, "partial"),  # 5% collisions: neither parked nor crashing
        (0.0, 0.70, 0.62, "crashes"),
        (0.0, 0.0, 1.0, "crashes"),
        (0.2, 2.5, 0.3, "partial"),
    ],
)
def test_classify_thresholds(final, gates, collisions, outcome):
    assert ro.classify(run("mamdani", 5, final, gates, collisions)) == outcome


def metrics_rows(reward, seed, gates, success, **tails):
    """One row per iteration 1..I; gates/success: (I,) lists; tails: constant keys."""
    rows = []
    for i, (g, s) in enumerate(zip(gates, success, strict=True), start=1):
        row = {"iteration": i, "seed": seed, "reward": reward}
        row.update(gates_passed=g, success_rate=s, **tails)
        rows.append(row)
    return rows


def test_run_rows_milestones_tail_and_order(tmp_path):
    n = 30
    racing_gates = [min(6.0, 0.25 * i) for i in range(n)]  # >= 0.5 from iteration 3
    racing_success = [0.0] * 10 + [0.6] * (n - 10)  # >= 0.5 from iteration 11
    metrics = metrics_rows(
        "sugeno",
        8,
        racing_gates,
        racing_success,
        episode_length=1300.0,
        learning_rate=2e-3,
        kl_iteration=0.01,
        policy_std=0.7,
    )
    # A parked run: no gate, and an older metrics file without kl_iteration / std;
    # its episode means are null (no episode ended) in the last iterations.
    parked = metrics_rows("nonfuzzy", 5, [0.0] * n, [0.0] * n, learning_rate=1e-6)
    for row in parked[-3:]:
        row["success_rate"] = None
    metrics += parked
    path = tmp_path / "metrics.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in metrics))
    ev = {
        "runs": [
            run("sugeno", 8, 0.99, 5.99, 0.01, lap=3.2),
            run("nonfuzzy", 5, 0.0, 0.0, 0.0),
        ]
    }
    rows = ro.run_rows({"easy": ev}, {"easy": fg.read_metrics(path)})
    # the paper's formulation order, not eval.json's
    assert [(r["reward"], r["outcome"]) for r in rows] == [
        ("nonfuzzy", "parked"),
        ("sugeno", "races"),
    ]
    parked_row, racing = rows
    assert racing["first_gate_iteration"] == 3
    assert racing["half_finish_iteration"] == 11
    its = [r["iteration"] for r in metrics[:n]]
    assert racing["convergence_iteration"] == fg.convergence_iteration(
        its, racing_gates
    )
    assert racing["tail_success_rate"] == pytest.approx(0.6)
    assert racing["tail_episode_length"] == 1300.0
    assert racing["tail_learning_rate"] == pytest.approx(2e-3)
    assert racing["tail_kl_iteration"] == pytest.approx(0.01)
    assert racing["tail_policy_std"] == pytest.approx(0.7)
    assert parked_row["first_gate_iteration"] is None
    assert parked_row["convergence_iteration"] is None  # nothing learned
    assert parked_row["tail_success_rate"] == 0.0  # the nulls are skipped
    assert parked_row["tail_kl_iteration"] is None  # not logged by that run
    assert parked_row["tail_learning_rate"] == pytest.approx(1e-6)


def test_run_rows_without_metrics_and_the_table():
    ev = {
        "runs": [
            run("mamdani", 5, 0.0, 0.7, 0.62),
            run("mamdani", 8, 0.996, 5.99, 0.004, lap=3.05),
            run("nonfuzzy", 5, 0.999, 6.0, 0.0, lap=2.88),
        ]
    }
    rows = ro.run_rows({"hard": ev}, {})
    assert all(r["first_gate_iteration"] is None for r in rows)
    counts = ro.outcome_counts(rows)
    assert counts == {
        "hard": {
            "nonfuzzy": {"races": 1, "parked": 0, "crashes": 0, "partial": 0},
            "mamdani": {"races": 1, "parked": 0, "crashes": 1, "partial": 0},
        }
    }
    table = ro.outcomes_table(rows)
    assert "| hard | mamdani | 1 | 0 | 1 | 0 |" in table
    line = next(
        row for row in table.splitlines() if row.startswith("| hard | mamdani | 5")
    )
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[3:8] == ["crashes", "0.0", "0.70", "62.0", "-"]
    assert cells[8:] == ["-"] * 8  # no metrics: no milestones, no tail


def test_rows_repeated_by_a_resumed_run_count_once():
    """A run resumed from checkpoint 2 writes iterations 3-4 again: the later rows
    are the run's history (as in the table's curves), not extra iterations."""
    first = metrics_rows("mamdani", 5, [0.0] * 4, [0.0] * 4, learning_rate=1e-3)
    again = metrics_rows("mamdani", 5, [0.0] * 4, [0.9] * 4, learning_rate=2e-3)[2:]
    ev = {"runs": [run("mamdani", 5, 0.95, 5.9, 0.01)]}
    (row,) = ro.run_rows({"easy": ev}, {"easy": first + again})
    assert row["half_finish_iteration"] == 3
    # 4 iterations, the last two from the resumed segment
    assert row["tail_success_rate"] == pytest.approx((0.0 + 0.0 + 0.9 + 0.9) / 4)
    assert row["tail_learning_rate"] == pytest.approx(1.5e-3)


def test_gate_losses_isolate_each_gates_own_loss():
    # 10% lost at gate 1, then none, then 50% of those left at the last gate
    assert ro.gate_losses([1.0, 0.9, 0.9, 0.45]) == pytest.approx([0.0, 0.1, 0.0, 0.5])
    # a gate no episode reaches has no loss to report
    assert ro.gate_losses([0.5, 0.0, 0.0]) == pytest.approx([0.5, 1.0, None])


def test_gate_losses_pool_the_seeds_episodes_in_the_table():
    a = run("sugeno", 5, 0.6, 5.0, 0.4)
    b = run("sugeno", 8, 0.2, 3.0, 0.8)
    a["per_gate_success"] = [1.0, 0.8, 0.6]
    b["per_gate_success"] = [1.0, 0.4, 0.2]
    rows = ro.run_rows({"hard": {"runs": [a, b]}}, {})
    assert rows[0]["gate_losses"] == pytest.approx([0.0, 0.2, 0.25])
    # pooled: 1.0, 0.6, 0.4 of the episodes pass gates 0-2 -> 0, 40, 33.3% lost
    pooled = ro.pooled_gate_losses(rows)
    assert pooled[("hard", "sugeno")] == pytest.approx([0.0, 0.4, 1 / 3])
    table = ro.outcomes_table(rows)
    assert "| Scenario | Formulation | lost at 0 | lost at 1 | lost at 2 |" in table
    assert "| hard | sugeno | 0.0 | 40.0 | 33.3 |" in table
