"""The H200 study's 45 runs flown with their last policy weights (``eval.json``) and
with the moving average of those weights (``eval_average.json``, decay 0.95,
`PPOConfig.policy_average`) on the same 5000 tracks a run: per scenario and
formulation each seed's final-gate success both ways, mean and seed minimum, the
issue "Fuzzy rewards that race"'s bars both ways, and the paired differences.

    python docs/data/2026-12-23-gpu-h200-study-average/summarise.py > summary.md
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from scipy import stats

HERE = Path(__file__).parent / "study" / "study"
BARS = {"easy": 98.0, "medium": 95.0, "hard": 90.0}  # mean final-gate success
SCENARIOS = tuple(BARS)
REWARDS = ("nonfuzzy", "mamdani", "sugeno")


def runs(name: str) -> dict[tuple[str, str, int], dict]:
    """(scenario, reward, seed) -> that run's row of ``name``."""
    return {(r["scenario"], r["reward"], r["seed"]): r
            for r in json.loads((HERE / name).read_text())["runs"]}  # fmt: skip


def main() -> None:
    last, average = runs("eval.json"), runs("eval_average.json")
    assert last.keys() == average.keys()
    seeds = sorted({k[2] for k in last})
    print("# Last weights against their moving average (H200, 45 runs, one program)\n")
    print(f"Final-gate success % per seed ({', '.join(map(str, seeds))}): last -> "
          "average; mean and seed minimum; lap s (mean over seeds).\n")  # fmt: skip
    print("| scenario | formulation | per seed | mean | min | lap s |")
    print("|---|---|---|---|---|---|")
    bars = {"last": 0, "average": 0}
    diffs = []
    for sc in SCENARIOS:
        for rw in REWARDS:
            a = [100 * last[(sc, rw, s)]["final_gate_success"] for s in seeds]
            b = [100 * average[(sc, rw, s)]["final_gate_success"] for s in seeds]
            diffs += [y - x for x, y in zip(a, b, strict=True)]
            laps = [
                statistics.mean(
                    t for s in seeds
                    if (t := table[(sc, rw, s)]["mean_lap_time"]) is not None
                )
                for table in (last, average)
            ]  # fmt: skip
            for name, f in (("last", a), ("average", b)):
                mean = statistics.mean(f)
                bars[name] += (mean >= BARS[sc]) + (min(f) >= mean - 5)
            per_seed = ", ".join(f"{x:.1f}->{y:.1f}" for x, y in zip(a, b, strict=True))
            print(
                f"| {sc} | {rw} | {per_seed} | {statistics.mean(a):.1f} -> "
                f"{statistics.mean(b):.1f} | {min(a):.1f} -> {min(b):.1f} | "
                f"{laps[0]:.2f} -> {laps[1]:.2f} |"
            )
    up = sum(d > 0 for d in diffs)
    down = sum(d < 0 for d in diffs)
    print(f"\nBars met (mean and seed minimum, 18 in all): last {bars['last']}, "
          f"average {bars['average']}.\n")  # fmt: skip
    print(f"Paired over the 45 runs: the average higher in {up}, lower in {down}, "
          f"equal in {len(diffs) - up - down}; mean change "
          f"{statistics.mean(diffs):+.2f} points (median "
          f"{statistics.median(diffs):+.2f}); sign test p = "
          f"{stats.binomtest(up, up + down).pvalue:.4f}; Wilcoxon signed-rank p = "
          f"{stats.wilcoxon([d for d in diffs if d]).pvalue:.4f}.")  # fmt: skip
    for sc in SCENARIOS:
        d = diffs[SCENARIOS.index(sc) * 15:(SCENARIOS.index(sc) + 1) * 15]
        print(f"- {sc}: mean change {statistics.mean(d):+.2f}, higher in "
              f"{sum(x > 0 for x in d)}, lower in {sum(x < 0 for x in d)} of 15")  # fmt: skip


if __name__ == "__main__":
    main()
