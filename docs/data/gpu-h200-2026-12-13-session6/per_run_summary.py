"""Per-run summary of the session-6 GPU protocol (run from the repo root):
    PYTHONPATH=. python docs/data/gpu-h200-2026-12-13-session6/per_run_summary.py > .../per_run_summary.txt
For each of the 45 runs: the 5000-episode evaluation beside the training curve's
milestones (first iteration with gates_passed >= 0.5 and success >= 0.5, the run's own
convergence iteration by the table's rule) and, over the last 10 iterations, the
optimiser's state, the mean fuzzy output R the run collects per step (0 for nonfuzzy;
its maximum, 5/6, is hovering at the target) and the policy's action std."""

import gzip
import json
import pathlib
from collections import defaultdict

import numpy as np

from experiments.figures import convergence_iteration

HERE = pathlib.Path(__file__).parent
# reward/vd is w_vd * R * dt per step (w_vd = 5, dt = 0.01): divide to read R itself
VD_PER_STEP_AT_R1 = 5 * 0.01


def first(its, vals, bar):
    hit = np.nonzero(np.asarray(vals) >= bar)[0]
    return int(its[hit[0]]) if hit.size else None


def fmt(x):
    return "-" if x is None else str(x)


for scenario in ("easy", "medium", "hard"):
    rows = defaultdict(list)
    with gzip.open(HERE / scenario / "metrics.jsonl.gz", "rt") as f:
        for line in f:
            r = json.loads(line)
            rows[(r["reward"], r["seed"])].append(r)
    ev = json.load(open(HERE / scenario / "eval.json"))
    print(f"== {scenario}")
    print(
        "reward    seed | eval: final  gates  coll | train: gate>=0.5 succ>=0.5 conv"
        " | last 10 its: succ  ep_len  lr_median  kl_iter_max  ret   R_vd  std"
    )
    for run in ev["runs"]:
        m = rows[(run["reward"], run["seed"])]
        its = np.array([r["iteration"] for r in m])
        g = [r["gates_passed"] for r in m]
        s = [r["success_rate"] for r in m]
        tail = m[-10:]
        print(
            f"{run['reward']:9s} {run['seed']:3d} | "
            f"{100 * run['final_gate_success']:10.1f}% {run['mean_gates_passed']:5.2f}"
            f" {100 * run['collision_rate']:4.0f}% | "
            f"{fmt(first(its, g, 0.5)):>16s} {fmt(first(its, s, 0.5)):>9s}"
            f" {fmt(convergence_iteration(its, g)):>4s} | "
            f"{np.mean([r['success_rate'] for r in tail]):15.2f}"
            f" {np.mean([r['episode_length'] for r in tail]):7.0f}"
            f" {np.median([r['learning_rate'] for r in tail]):10.1e}"
            f" {max(r['kl_iteration'] for r in tail):12.4f}"
            f" {np.mean([r['episode_return'] for r in tail]):5.1f}"
            f" {np.mean([r['reward/vd'] for r in tail]) / VD_PER_STEP_AT_R1:6.3f}"
            f" {np.mean([r['policy_std'] for r in tail]):4.2f}"
        )
    print()
