"""The iteration budget on Hard (one H200 lease, 2026-12-24 afternoon): the same 30
runs of the defaults (every formulation, ten seeds) scored at 400, 800, 1200 and
1600 iterations (``fars-train --from``: a branch continues a run exactly, and no
default schedule depends on the budget), against the protocol's Hard bars; the
average's decay 0.9 against 0.95 (``average_short``); and the pool of every
distinct Hard run of the defaults at 400 iterations on the H200 (the noon folder's,
with this folder's two new 400-iteration programs added).

    python docs/data/2026-12-24-gpu-h200-budget/summarise.py > summary.md
    python docs/data/2026-12-24-gpu-h200-budget/summarise.py --figure \
        docs/img/2026-12-24-h200-hard-budget.png   # every run across the budgets
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import statistics
from pathlib import Path
from typing import Any

from experiments.paired import paired_table

HERE = Path(__file__).parent
NOON = HERE.parent / "2026-12-24-gpu-h200-noise-average"
BUDGETS = {400: "defaults10", 800: "defaults10_800", 1200: "defaults10_1200",
           1600: "defaults10_1600"}  # fmt: skip
REWARDS = ("nonfuzzy", "mamdani", "sugeno")
PROTOCOL_SEEDS = (5, 8, 16, 32, 36)
BAR, SPREAD = 90.0, 5.0  # the Hard bars: mean >= 90, min >= mean - 5
DECAYS = {"policy_average=0.9": "0.9", "policy_average=0.95": "0.95"}


def load(path: Path) -> Any:
    """A module by its file path (the noon folder's summariser)."""
    spec = importlib.util.spec_from_file_location(path.parent.name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def final_gate(folder: Path, eval_name: str = "eval.json") -> dict[tuple, float]:
    """(group, seed) -> final-gate success % of a folder's Hard evaluation (group:
    the reward, or "reward [cell]" where the program swept a field)."""
    data = json.loads((folder / "hard" / eval_name).read_text())
    return {
        (r["group"], r["seed"]): 100 * r["final_gate_success"] for r in data["runs"]
    }


def bars(f: list[float]) -> str:
    """The mean, minimum and whether both Hard bars hold."""
    m = statistics.mean(f)
    ok = m >= BAR and min(f) >= m - SPREAD
    return f"{m:.1f} [{min(f):.1f}, {max(f):.1f}] | {'**met**' if ok else 'not met'}"


def share_of_fives(f: list[float]) -> float:
    """The share of every five-run subset of the runs that meets both Hard bars (all
    C(n, 5) of them: the chance that a five-seed study drawn from these runs would)."""
    fives = list(itertools.combinations(f, 5))
    ok = sum(
        statistics.mean(c) >= BAR and min(c) >= statistics.mean(c) - SPREAD
        for c in fives
    )
    return ok / len(fives)


def budget_table() -> None:
    print("## The same runs at four budgets\n")
    print(
        "Hard, the defaults, seeds 1, 2, 3, 4, 5, 6, 8, 16, 32, 36 (in that order), "
        "one 30-run program continued with `fars-train --from`; final-gate success % "
        "of the mode over 5000 episodes, the moving average of the weights (`last`: "
        "the same runs' last weights; 1600 was not scored with them). Bars: mean >= "
        f"{BAR:.0f}% and minimum >= mean - {SPREAD:.0f}; `5 seeds`: the protocol's "
        "seeds 5, 8, 16, 32, 36 alone; `of 252`: the share of the 252 five-run subsets "
        "of the ten that meet both bars. Lap share: the training episodes that finish "
        "the lap over the run's last 50 iterations (the stochastic policy).\n"
    )
    print(
        "| its | formulation | per seed | mean [min, max] (10) | bars (10) | std "
        "| under 90% | mean [min, max] (5 seeds) | bars (5) | of 252 "
        "| last: mean [min, max] | lap share |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for its, name in BUDGETS.items():
        avg = final_gate(HERE / name)
        last_file = HERE / name / "hard" / "eval_last.json"
        last = final_gate(HERE / name, "eval_last.json") if last_file.exists() else {}
        runs = json.loads((HERE / name / "runs.json").read_text())["runs"]
        for rw in REWARDS:
            seeds = sorted(s for g, s in avg if g == rw)
            f = [avg[(rw, s)] for s in seeds]
            five = [avg[(rw, s)] for s in PROTOCOL_SEEDS]
            lap = statistics.mean(
                r["tail_success_rate"] for r in runs if r["reward"] == rw
            )
            lw = [last[(rw, s)] for s in seeds] if last else []
            last_cell = (
                f"{statistics.mean(lw):.1f} [{min(lw):.1f}, {max(lw):.1f}]"
                if lw
                else "-"
            )
            print(
                f"| {its} | {rw} | {', '.join(f'{x:.1f}' for x in f)} | {bars(f)} "
                f"| {statistics.stdev(f):.1f} | {sum(x < BAR for x in f)} "
                f"| {bars(five)} | {share_of_fives(f):.2f} | {last_cell} "
                f"| {100 * lap:.1f}% |"
            )
    print()


def run_by_run() -> None:
    print("## Run by run, from one budget to the next\n")
    print(
        "Each run against itself at the budget before: higher / lower, the mean "
        "change in points, the largest fall.\n"
    )
    print("| from | to | formulation | higher / lower | mean change | largest fall |")
    print("|---|---|---|---|---|---|")
    its = list(BUDGETS)
    for a, b in zip(its, its[1:], strict=False):
        fa, fb = final_gate(HERE / BUDGETS[a]), final_gate(HERE / BUDGETS[b])
        for rw in REWARDS:
            d = [fb[k] - fa[k] for k in fa if k[0] == rw]
            print(
                f"| {a} | {b} | {rw} | {sum(x > 0 for x in d)} / "
                f"{sum(x < 0 for x in d)} | {statistics.mean(d):+.1f} "
                f"| {min(d):+.1f} |"
            )
    print()


def decays() -> None:
    """average_short: the decays 0.9 and 0.95 on the same runs (the average does not
    feed back), and the same runs' last weights (decay 0)."""
    folder = HERE / "average_short"
    rows = json.loads((folder / "runs.json").read_text())["runs"]
    print("## The average's decay: 0 (the last weights), 0.9, 0.95\n")
    print(paired_table(rows, "policy_average=0.95"))
    avg, last = final_gate(folder), final_gate(folder, "eval_last.json")
    print(
        "Scored three ways on the same 5000 tracks (`last`: fars-eval --weights last, "
        "the same runs in both cells, so one cell's):\n"
    )
    print("| formulation | decay 0 (last) | 0.9 | 0.95 |")
    print("|---|---|---|---|")
    for rw in ("mamdani", "sugeno"):
        cells = []
        for source, label in ((last, "policy_average=0.95"),
                              (avg, "policy_average=0.9"),
                              (avg, "policy_average=0.95")):  # fmt: skip
            f = [v for (g, _), v in source.items() if g == f"{rw} [{label}]"]
            cells.append(f"{statistics.mean(f):.1f} [{min(f):.1f}, {max(f):.1f}]")
        print(f"| {rw} | {' | '.join(cells)} |")
    print()


def pool(noon: Any, morning: Any) -> dict[str, list[dict[str, Any]]]:
    """Every distinct Hard run of the defaults at 400 iterations on the H200, by
    program: the noon folder's pool with defaults10 and average_short's 0.95 cell
    (``noon``, ``morning``: the two earlier folders' summarisers)."""
    by_program = noon.defaults_by_program(morning, noon.ablation_rows())
    by_program["defaults10"] = morning.runs_of(HERE / "defaults10" / "hard")
    by_program["average_short"] = [
        r
        for r in morning.runs_of(HERE / "average_short" / "hard")
        if r["label"] == "policy_average=0.95"
    ]
    return by_program


def draw_budgets(path: Path) -> None:
    """Each run's final-gate success at each budget (a line a run), a panel a
    formulation, the mean as a bold line, the Hard bar of 90% dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scores = {its: final_gate(HERE / name) for its, name in BUDGETS.items()}
    its = list(BUDGETS)
    fig, axes = plt.subplots(1, 3, figsize=(9.6, 3.6), dpi=110, sharey=True)
    for ax, rw in zip(axes, REWARDS, strict=True):
        seeds = sorted(s for g, s in scores[400] if g == rw)
        for k, s in enumerate(seeds):
            ax.plot(its, [scores[i][(rw, s)] for i in its], color=f"C{k}", lw=0.9,
                    marker="o", ms=3, label=f"seed {s}")  # fmt: skip
        means = [statistics.mean(scores[i][(rw, s)] for s in seeds) for i in its]
        ax.plot(its, means, color="black", lw=2.4, label="mean")
        for i, m in zip(its, means, strict=True):
            ax.annotate(f"{m:.1f}", (i, m), textcoords="offset points",
                        xytext=(0, -12), ha="center", fontsize=7)  # fmt: skip
        ax.axhline(BAR, color="grey", ls="--", lw=1)
        ax.set_title(rw, fontsize=10)
        ax.set_xticks(its)
        ax.set_xlabel("PPO iterations")
    axes[0].set_ylabel("final-gate success % (5000 episodes)")
    axes[0].set_ylim(60, 100)
    axes[-1].legend(fontsize=6, loc="lower right", ncol=2)
    fig.suptitle("Hard, the defaults: the same 30 runs continued (one H200)",
                 fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", type=Path, help="draw the runs across budgets")
    args = parser.parse_args()
    if args.figure:
        draw_budgets(args.figure)
        return
    budget_table()
    run_by_run()
    decays()
    noon = load(NOON / "summarise.py")
    morning = noon.morning_module()
    by_program = pool(noon, morning)
    morning.repeats(by_program, "45, 45, 40, 20, 20, 40, 80, 40, 30 and 40")
    morning.pooled(by_program)


if __name__ == "__main__":
    main()
