"""Two H200 programs of the protocol (the study on seeds 5, 8, 16, 32, 36 and its
replicate on seeds 1, 2, 3, 4, 6), each run flown with its last policy weights and
with the moving average of those weights (decay 0.95, `PPOConfig.policy_average`)
on the same 5000 tracks: per scenario and formulation each seed's final-gate success
both ways, mean and seed minimum, the issue "Fuzzy rewards that race"'s bars both
ways, and the paired differences; then both programs pooled (10 seeds a cell),
Hard's runs by when they learned (with their training episodes of the last 50
iterations), and Hard with the better of each run's two weights.

    python docs/data/2026-12-23-gpu-h200-study-average/summarise.py > summary.md
"""

from __future__ import annotations

import json
import lzma
import statistics
from pathlib import Path

from scipy import stats

HERE = Path(__file__).parent
FOLDERS = {"study": HERE / "study" / "study", "replicate": HERE / "replicate" / "study"}
BARS = {"easy": 98.0, "medium": 95.0, "hard": 90.0}  # mean final-gate success
SCENARIOS = tuple(BARS)
REWARDS = ("nonfuzzy", "mamdani", "sugeno")
Runs = dict[tuple[str, str, int], dict]


def by_weights(folder: Path) -> dict[str, Runs]:
    """{"last": runs, "average": runs} from the folder's evaluations (each file
    records its ``weights``: the study's eval.json flew the last weights, the
    replicate's the average), runs keyed by (scenario, reward, seed)."""
    out = {}
    for path in sorted(folder.glob("eval*.json")):
        data = json.loads(path.read_text())
        out[data["weights"]] = {(r["scenario"], r["reward"], r["seed"]): r
                                for r in data["runs"]}  # fmt: skip
    assert out.keys() == {"last", "average"} and out["last"].keys() == out[
        "average"
    ].keys()
    return out


def pct(runs: Runs, sc: str, rw: str, seeds: list[int]) -> list[float]:
    return [100 * runs[(sc, rw, s)]["final_gate_success"] for s in seeds]


def report(title: str, weights: dict[str, Runs]) -> None:
    last, average = weights["last"], weights["average"]
    seeds = sorted({k[2] for k in last})
    print(f"\n## {title}\n")
    print(f"Final-gate success % per seed ({', '.join(map(str, seeds))}): last -> "
          "average; mean and seed minimum; lap s (mean over seeds).\n")  # fmt: skip
    print("| scenario | formulation | per seed | mean | min | lap s |")
    print("|---|---|---|---|---|---|")
    bars = {"last": 0, "average": 0}
    diffs: dict[str, list[float]] = {sc: [] for sc in SCENARIOS}
    for sc in SCENARIOS:
        for rw in REWARDS:
            a, b = pct(last, sc, rw, seeds), pct(average, sc, rw, seeds)
            diffs[sc] += [y - x for x, y in zip(a, b, strict=True)]
            laps = [
                statistics.mean(
                    t for s in seeds
                    if (t := runs[(sc, rw, s)]["mean_lap_time"]) is not None
                )
                for runs in (last, average)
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
    every = [d for sc in SCENARIOS for d in diffs[sc]]
    up, down = sum(d > 0 for d in every), sum(d < 0 for d in every)
    for name, runs in (("last", last), ("average", average)):
        low = sum(100 * r["final_gate_success"] < 90 for r in runs.values())
        race = sum(r["final_gate_success"] >= 0.5 for r in runs.values())
        print(f"\n{name}: {bars[name]} of 18 bars met (mean and seed minimum), "
              f"{race} of {len(runs)} runs race, {low} under 90%.", end="")  # fmt: skip
    print(f"\n\nPaired over the {len(every)} runs: the average higher in {up}, lower "
          f"in {down}, equal in {len(every) - up - down}; mean change "
          f"{statistics.mean(every):+.2f} points (median "
          f"{statistics.median(every):+.2f}); sign test p = "
          f"{stats.binomtest(up, up + down).pvalue:.2g}; Wilcoxon signed-rank p = "
          f"{stats.wilcoxon([d for d in every if d]).pvalue:.2g}.\n")  # fmt: skip
    for sc in SCENARIOS:
        d = diffs[sc]
        higher, lower = sum(x > 0 for x in d), sum(x < 0 for x in d)
        print(f"- {sc}: mean change {statistics.mean(d):+.2f}, higher in {higher}, "
              f"lower in {lower} of {len(d)}")  # fmt: skip


TAIL = range(351, 401)  # the last 50 training iterations
TAIL_KEYS = ("success_rate", "collision", "episode_length")


def training_tail(folder: Path) -> dict[tuple[str, str, int], tuple[float, ...]]:
    """(scenario, reward, seed) -> the means of TAIL_KEYS over the TAIL iterations
    of the folder's training metrics (stochastic policy; `collision` the share of
    ended episodes that ended in a collision, after the lap too)."""
    runs = json.loads((folder / "config.json").read_text())["runs"]
    scenario = {(r["reward"], r["seed"], r["variant"]): r["sweep"]["scenario"]
                for r in runs}  # fmt: skip
    sums: dict[tuple, list[list[float]]] = {}
    with lzma.open(folder / "metrics.jsonl.xz", "rt") as f:
        for line in f:
            m = json.loads(line)
            if m["iteration"] in TAIL:
                key = (scenario[(m["reward"], m["seed"], m["variant"])], m["reward"],
                       m["seed"])  # fmt: skip
                sums.setdefault(key, []).append([m[k] for k in TAIL_KEYS])
    return {k: tuple(statistics.mean(c) for c in zip(*v, strict=True))
            for k, v in sums.items()}  # fmt: skip


def hard_by_learning(folders: dict[str, dict[str, Runs]]) -> None:
    """Hard's runs of both programs, flown with the average, ordered by the first
    iteration at which half their training episodes finish (runs.json's
    ``half_finish_iteration``): early learners (before 200) against late ones, and
    the rank correlation of that iteration and of the lap with final-gate success;
    beside each, its training episodes over the last 50 iterations."""
    print("\n## Hard: when a run learned against how it flies (average weights)\n")
    print("Training, iterations 351-400 (the stochastic policy): the share of "
          "episodes that finish the lap, that end in a collision (after the lap "
          "too), and their length in steps.\n")  # fmt: skip
    print("| formulation | program | seed | half finish | final gate % | lap s | "
          "training: lap | collision | length |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    groups: dict[str, list[tuple]] = {"nonfuzzy": [], "fuzzy": []}
    for name, weights in folders.items():
        half = {(r["scenario"], r["reward"], r["seed"]): r["half_finish_iteration"]
                for r in json.loads((FOLDERS[name].parent / "runs.json").read_text())[
                    "runs"]}  # fmt: skip
        tail = training_tail(FOLDERS[name])
        for (sc, rw, seed), r in weights["average"].items():
            if sc == "hard":
                row = (rw, name, seed, half[(sc, rw, seed)],
                       100 * r["final_gate_success"], r["mean_lap_time"],
                       tail[(sc, rw, seed)])  # fmt: skip
                groups["nonfuzzy" if rw == "nonfuzzy" else "fuzzy"].append(row)
    for rows in groups.values():
        for rw, name, seed, it, f, lap, tail in sorted(rows, key=lambda x: x[3]):
            ok, hit, steps = tail
            print(f"| {rw} | {name} | {seed} | {it} | {f:.1f} | {lap:.2f} | "
                  f"{ok:.2f} | {hit:.2f} | {steps:.0f} |")  # fmt: skip
    for kind, rows in groups.items():
        its, f, laps = zip(*[(x[3], x[4], x[5]) for x in rows], strict=True)
        hover = [x for x in rows if x[6][1] < 0.7]  # episodes run on after the lap
        early = [x[4] for x in rows if x[3] < 200]
        late = [x[4] for x in rows if x[3] >= 200]
        low = [sum(v < 90 for v in g) for g in (early, late)]
        test = stats.fisher_exact([[low[0], len(early) - low[0]],
                                   [low[1], len(late) - low[1]]])  # fmt: skip
        rho_it = stats.spearmanr(its, f).statistic
        rho_lap = stats.spearmanr(laps, f).statistic
        print(f"\n{kind} ({len(rows)} runs): under 90% {low[0]} of {len(early)} early "
              f"learners (half finish before 200), {low[1]} of {len(late)} late "
              f"(Fisher p = {test.pvalue:.2g}); Spearman of the half-finish iteration "
              f"with final-gate success {rho_it:+.2f}, of the lap {rho_lap:+.2f}. "
              f"{len(hover)} run on after the lap in training (collision share under "
              f"0.7), {sum(x[3] < 200 for x in hover)} of them early learners; the "
              f"other {len(rows) - len(hover)} crash after it, "
              f"{sum(x[3] < 200 for x in rows if x not in hover)} of them early.",
              end="")  # fmt: skip
    print()


def best_of_two(folders: dict[str, dict[str, Runs]]) -> None:
    """Hard's mean and seed minimum if each run were flown with the better of its
    two weights on these same tracks: an upper bound on what choosing between them
    (on validation tracks) could reach."""
    print("\n## Hard: the better of each run's two weights (an upper bound)\n")
    print("| program | formulation | mean | min |")
    print("|---|---|---|---|")
    for name, weights in folders.items():
        for rw in REWARDS:
            keys = [k for k in weights["last"] if k[:2] == ("hard", rw)]
            best = [100 * max(weights[w][k]["final_gate_success"]
                              for w in ("last", "average")) for k in keys]  # fmt: skip
            print(f"| {name} | {rw} | {statistics.mean(best):.1f} | {min(best):.1f} |")


def main() -> None:
    print("# Last weights against their moving average (H200, two 45-run programs)")
    folders = {name: by_weights(path) for name, path in FOLDERS.items()}
    for name, weights in folders.items():
        report(f"The {name}", weights)
    pooled = {w: {k: v for f in folders.values() for k, v in f[w].items()}
              for w in ("last", "average")}  # fmt: skip
    report("Both programs pooled (10 seeds a cell)", pooled)
    hard_by_learning(folders)
    best_of_two(folders)


if __name__ == "__main__":
    main()
