"""What each of the session-6 runs did (run from the repo root):
    PYTHONPATH=. python docs/data/gpu-h200-2026-12-13-session6/per_run_summary.py \
        > docs/data/gpu-h200-2026-12-13-session6/per_run_summary.txt
experiments.run_outcomes' table (the one `python -m experiments.paper` now writes as
RESULTS/runs.md), then, per fuzzy run, the mean fuzzy output R it collected per step
over the last 10 iterations (reward/vd is w_vd * R * dt, w_vd = 5, dt = 0.01; R's
maximum, 5/6, is hovering slowly at the target)."""

import lzma
import json
import pathlib

import numpy as np

from experiments.run_outcomes import TAIL, outcomes_table, run_rows

HERE = pathlib.Path(__file__).parent
VD_PER_STEP_AT_R1 = 5 * 0.01
SCENARIOS = ("easy", "medium", "hard")

evals = {s: json.load(open(HERE / s / "eval.json")) for s in SCENARIOS}
metrics = {
    s: [json.loads(line) for line in lzma.open(HERE / s / "metrics.jsonl.xz", "rt")]
    for s in SCENARIOS
}
rows = run_rows(evals, metrics)
print(outcomes_table(rows))
print(f"R collected per step, mean of the last {TAIL} iterations (fuzzy runs)")
for r in rows:
    if r["reward"] == "nonfuzzy":
        continue
    mine = [
        m
        for m in metrics[r["scenario"]]
        if (m["reward"], m["seed"]) == (r["reward"], r["seed"])
    ]
    vd = np.mean([m["reward/vd"] for m in mine[-TAIL:]]) / VD_PER_STEP_AT_R1
    print(
        f"{r['scenario']:7s} {r['reward']:8s} {r['seed']:3d} {r['outcome']:8s} R = {vd:.3f}"
    )
