"""The night's H100 runs side by side: per scenario and formulation the final-gate
success of each seed at iteration 400 (the protocol's) and 350 (`checkpoint:350`),
mean [min, max], seed std (population, as table.md), the mean lap and the iteration
at which half the training episodes first finish (runs.json's
``half_finish_iteration``, `experiments.run_outcomes`); then the bars of the issue
"Fuzzy rewards that race" for the study, and the seeds' 350-to-400 change.

    python docs/data/2026-12-23-gpu-h100-study-night/summarise.py > summary.md
"""

from __future__ import annotations

import json
import statistics
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).parent
SEEDS = (5, 8, 16, 32, 36)
BARS = {"easy": 98.0, "medium": 95.0, "hard": 90.0}  # mean final-gate success


def half_finish(results: Path) -> dict[tuple[str, str, int], int | None]:
    """(scenario, group, seed) -> the first iteration with success_rate >= 0.5, from
    the figures stage's runs.json (`experiments.run_outcomes`'s
    ``half_finish_iteration``; the group is "reward [variant]" in a sweep)."""
    runs = json.loads((results / "runs.json").read_text())["runs"]
    return {(r["scenario"], r["reward"], r["seed"]): r["half_finish_iteration"]
            for r in runs}  # fmt: skip


def groups(folder: Path, name: str = "eval.json") -> dict[tuple, list[dict]]:
    """(scenario, reward, variant label without the scenario) -> runs by seed."""
    scenario = json.loads((folder / "config.json").read_text())["scenario"]
    out: dict[tuple, list[dict]] = defaultdict(list)
    for r in json.loads((folder / name).read_text())["runs"]:
        label = ",".join(
            p for p in r.get("variant_label", "").split(",")
            if p and not p.startswith("scenario=")
        )  # fmt: skip
        out[(r.get("scenario", scenario), r["reward"], label)].append(r)
    for runs in out.values():
        runs.sort(key=lambda r: SEEDS.index(r["seed"]))
    return out


def pct(runs: list[dict]) -> list[float]:
    return [100 * r["final_gate_success"] for r in runs]


def table(folder: Path, title: str, earlier: str | None = None) -> None:
    hf = half_finish(folder.parent)
    late = groups(folder, earlier) if earlier else {}
    print(f"\n## {title}\n")
    head = "| scenario | formulation | final gate % per seed (5, 8, 16, 32, 36) | mean [min, max] | std | lap s | half finish per seed (mean) |"
    rule = "|---|---|---|---|---|---|---|"
    if earlier:
        head += " at iteration 350: per seed | mean |"
        rule += "---|---|"
    print(head)
    print(rule)
    for (sc, reward, label), runs in groups(folder).items():
        f = pct(runs)
        laps = [r["mean_lap_time"] for r in runs if r["mean_lap_time"] is not None]
        name = reward + (f" [{label}]" if label else "")
        its = [hf[(sc, name, r["seed"])] for r in runs]
        done = [i for i in its if i is not None]
        line = (
            f"| {sc} | {name} | {', '.join(f'{x:.1f}' for x in f)} | "
            f"{statistics.mean(f):.1f} [{min(f):.1f}, {max(f):.1f}] | "
            f"{statistics.pstdev(f):.1f} | {statistics.mean(laps):.2f} | "
            f"{', '.join('-' if i is None else str(i) for i in its)} "
            f"({statistics.mean(done):.0f}) |"
        )
        if earlier:
            g = pct(late[(sc, reward, label)])
            line += f" {', '.join(f'{x:.1f}' for x in g)} | {statistics.mean(g):.1f} |"
        print(line)


def bars(folder: Path) -> None:
    print("\n## The study against the bars (mean >= 98 / 95 / 90%, seed minimum >= mean - 5)\n")
    print("| scenario | formulation | races | mean | bar | seed minimum | bar |")
    print("|---|---|---|---|---|---|---|")
    for (sc, reward, _), runs in groups(folder).items():
        f = pct(runs)
        mean, low = statistics.mean(f), min(f)
        races = sum(x >= 50 for x in f)
        print(
            f"| {sc} | {reward} | {races} of {len(f)} | {mean:.1f} | "
            f"{'met' if mean >= BARS[sc] else 'missed'} | {low:.1f} | "
            f"{'met' if low >= mean - 5 else 'missed'} |"
        )


def moved(folder: Path) -> None:
    """Each run's final-gate success at 350 and 400: a run under 90% at 400 was
    under 90% at 350 too (a learned line) or not (the last iterate)."""
    now, then = groups(folder), groups(folder, "eval_iter350.json")
    pairs = [(a, b, k) for k in now for a, b in zip(pct(now[k]), pct(then[k]))]
    under = [(a, b, k) for a, b, k in pairs if a < 90]
    print("\n## Runs under 90% at iteration 400, and at 350\n")
    for a, b, k in under:
        print(f"- {k[0]} {k[1]}: {a:.1f}% at 400, {b:.1f}% at 350")
    was = [(a, b) for a, b, _ in pairs if b < 90]
    print(f"\n{len(under)} runs under 90% at 400, {len(was)} at 350; "
          f"{sum(b < 90 for a, b, _ in under)} of the former also at 350.")  # fmt: skip
    diffs = [a - b for a, b, _ in pairs]
    print(f"Change 350 -> 400 over the 45 runs: mean {statistics.mean(diffs):+.1f}, "
          f"min {min(diffs):+.1f}, max {max(diffs):+.1f} points.")  # fmt: skip


def main() -> None:
    study = HERE / "study/study"
    table(study, "The protocol as one program, the defaults of 2026-12-23 night",
          "eval_iter350.json")  # fmt: skip
    bars(study)
    moved(study)
    table(HERE / "discount_pair/easy", "Easy, the discounts 0.99 and 0.995 in one program")


if __name__ == "__main__":
    main()
