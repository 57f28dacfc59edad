"""Five Hard programs of one H200 lease (2026-12-24), each run flown with the moving
average of its weights (the default): every ablation's cells per seed beside its
same-program control, with the paired differences; then every Hard run trained with
the defaults in any H200 program of 2026-12-23/24 (this folder's controls and the
study and replicate of `../2026-12-23-gpu-h200-study-average/`), the same seed in
several programs: how much of the spread is the seed and how much the program, and
how often five such runs meet the Hard bars of the issue "Fuzzy rewards that race".

    python docs/data/2026-12-24-gpu-h200-hard-ablations/summarise.py > summary.md
    python docs/data/2026-12-24-gpu-h200-hard-ablations/summarise.py --figure \
        docs/img/2026-12-24-h200-hard-pooled.png   # the pooled runs, drawn
"""

from __future__ import annotations

import json
import lzma
import random
import statistics
from pathlib import Path

from scipy import stats

HERE = Path(__file__).parent
STUDY = HERE.parent / "2026-12-23-gpu-h200-study-average"
ABLATIONS = (
    "progress_floor",
    "progress8",
    "vd_floor10",
    "discount_pair",
    "retreat_half",
)
REWARDS = ("nonfuzzy", "mamdani", "sugeno")
BAR, SPREAD = 90.0, 5.0  # Hard: mean final-gate success >= 90%, seed min >= mean - 5
# The cell of each ablation that is the defaults (a same-program control); progress8
# changes every run, so it has none.
CONTROL = {
    "progress_floor": "vd_progress=4.0,vd_floor=0.0",
    "vd_floor10": "vd_floor=0.0",
    "discount_pair": "discount=0.995",
    "retreat_half": "vd_retreat=0.5",
}
Run = dict


def runs_of(folder: Path, eval_name: str = "eval.json") -> list[Run]:
    """The Hard runs of a folder's evaluation (average weights), with the training's
    statistics of its runs.json joined in (``half``: the half-finish iteration,
    ``tail``: the share of training episodes that finish the lap over the last 50
    iterations, the stochastic policy)."""
    data = json.loads((folder / eval_name).read_text())
    assert data["weights"] == "average", folder
    training = {}
    for r in json.loads((folder.parent / "runs.json").read_text())["runs"]:
        training[(r["scenario"], r["reward"], r["seed"])] = r
    out = []
    for r in data["runs"]:
        if r["scenario"] != "hard":
            continue
        # runs.json names a run by its group when its program sweeps a variant
        # other than the scenario ("mamdani [vd_floor=0.0]"), else by its reward
        label = r.get("variant_label") or ""
        if label.startswith("scenario="):  # a study: its variants are the scenarios
            label = ""
        group = r["group"] if label else r["reward"]
        train = training[("hard", group, r["seed"])]
        out.append(
            {
                **r,
                "label": label,
                "half": train["half_finish_iteration"],
                "tail": train["tail_success_rate"],
            }
        )
    return out


def pct(r: Run) -> float:
    return 100 * r["final_gate_success"]


def fmt_cell(rs: list[Run]) -> str:
    f = [pct(r) for r in rs]
    laps = [r["mean_lap_time"] for r in rs if r["mean_lap_time"] is not None]
    sd = statistics.stdev(f) if len(f) > 1 else 0.0
    return (
        f"{', '.join(f'{x:.1f}' for x in f)} | {statistics.mean(f):.1f} "
        f"[{min(f):.1f}, {max(f):.1f}] | {sd:.1f} | {statistics.mean(laps):.2f} | "
        f"{statistics.mean(r['half'] for r in rs):.0f} |"
    )


def ablation_tables(programs: dict[str, list[Run]]) -> None:
    print("## Each ablation beside its same-program control\n")
    print(
        "Final-gate success % per seed (the seeds in the order of the header), "
        "mean [min, max], seed std (pp), lap s, half finish (the first training "
        "iteration at which half the episodes finish; mean over seeds).\n"
    )
    for name in ABLATIONS:
        rs = programs[name]
        seeds = sorted({r["seed"] for r in rs})
        print(f"### {name} (seeds {', '.join(map(str, seeds))})\n")
        print(
            "| formulation | cell | per seed | mean [min, max] | std | lap s "
            "| half finish |"
        )
        print("|---|---|---|---|---|---|---|")
        cells = sorted({(r["reward"], r["label"]) for r in rs})
        for rw, label in cells:
            cell = sorted(
                (r for r in rs if (r["reward"], r["label"]) == (rw, label)),
                key=lambda r: r["seed"],
            )
            mark = " (control)" if label == CONTROL.get(name) else ""
            print(f"| {rw} | {label or 'all'}{mark} | {fmt_cell(cell)}")
        if name in CONTROL:
            print()
            for rw, label in cells:
                if label == CONTROL[name]:
                    continue
                ctl = {
                    r["seed"]: pct(r)
                    for r in rs
                    if (r["reward"], r["label"]) == (rw, CONTROL[name])
                }
                d = [
                    pct(r) - ctl[r["seed"]]
                    for r in rs
                    if (r["reward"], r["label"]) == (rw, label)
                ]
                up = sum(x > 0 for x in d)
                print(
                    f"- {rw} {label} against the control: {statistics.mean(d):+.1f} "
                    f"points on average, higher in {up} of {len(d)} seeds"
                )
        print()


def training_rows(name: str, root: Path = HERE) -> dict[tuple, dict]:
    """An ablation's training metrics keyed by (reward, seed, sweep, iteration), the
    timing fields left out (they differ between any two programs)."""
    runs = json.loads((root / name / "hard" / "config.json").read_text())["runs"]
    sweep = {r["variant"]: json.dumps(r["sweep"], sort_keys=True) for r in runs}
    out = {}
    with lzma.open(root / name / "hard" / "metrics.jsonl.xz", "rt") as f:
        for line in f:
            r = json.loads(line)
            key = (r["reward"], r["seed"], sweep[r["variant"]], r["iteration"])
            out[key] = {
                k: v for k, v in r.items() if k not in ("variant", "env_steps_per_s")
            }
    return out


def same_size_programs() -> None:
    """progress_floor and vd_floor10 are both 40-run programs, and they share 20
    runs (Mamdani and Sugeno, seeds 5, 8, 16, 32, 36, vd_progress 4, the floor 0 and
    1): whether each shared run's training is the same to the bit."""
    a, b = training_rows("progress_floor"), training_rows("vd_floor10")

    def floor_only(key: tuple) -> tuple:  # progress_floor's sweep without vd_progress
        sweep = json.loads(key[2])
        if sweep.pop("vd_progress") != 4.0:
            return ()
        return (key[0], key[1], json.dumps(sweep, sort_keys=True), key[3])

    shared = {floor_only(k): v for k, v in a.items() if floor_only(k)}
    same = sum(shared[k] == b[k] for k in shared)
    runs = {k[:3] for k in shared}
    print("## Two programs of the same size\n")
    print(
        f"progress_floor and vd_floor10 (40 runs each, other seeds and cells beside "
        f"them) share {len(runs)} runs: {same} of their {len(shared)} rows of "
        "training metrics (every run, every iteration, every statistic but the "
        "timing) are equal to the bit. In two programs of the same size the same seed "
        "and settings are the same run; the control cell of progress_floor is a copy, "
        "left out below.\n"
    )


def defaults_runs(programs: dict[str, list[Run]]) -> dict[str, list[Run]]:
    """Every distinct Hard run trained with the defaults, by program: the two study
    programs and this folder's control cells (progress_floor's left out: a copy of
    vd_floor10's, `same_size_programs`)."""
    out = {
        "study": runs_of(STUDY / "study" / "study", "eval_average.json"),
        "replicate": runs_of(STUDY / "replicate" / "study"),
    }
    for name, label in CONTROL.items():
        if name != "progress_floor":
            out[name] = [r for r in programs[name] if r["label"] == label]
    return out


def repeats(
    by_program: dict[str, list[Run]], sizes: str = "45, 45, 40, 20 and 20"
) -> None:
    print("## The same seed and settings in several programs\n")
    print(
        "Hard, the defaults, average weights; each program's final-gate success % "
        f"of the seed (`-`: the seed was not in that program; programs of {sizes} "
        "runs). The seed share: one minus the within-seed variance (pooled "
        "over seeds) over the variance of all runs, the intraclass correlation's "
        "estimate, 0 when the seed tells nothing of the outcome.\n"
    )
    names = list(by_program)
    print(f"| formulation | seed | {' | '.join(names)} | spread |")
    print("|---|---|" + "---|" * len(names) + "---|")
    for rw in REWARDS:
        within, seed_means, all_f = [], [], []
        seeds = sorted(
            {r["seed"] for rs in by_program.values() for r in rs if r["reward"] == rw}
        )
        for s in seeds:
            row = []
            for n in names:
                hit = [
                    pct(r) for r in by_program[n] if (r["reward"], r["seed"]) == (rw, s)
                ]
                row.append(hit[0] if hit else None)
            f = [x for x in row if x is not None]
            all_f += f
            if len(f) > 1:
                within.append(statistics.variance(f))
                seed_means.append(statistics.mean(f))
            cells = " | ".join("-" if x is None else f"{x:.1f}" for x in row)
            print(f"| {rw} | {s} | {cells} | {max(f) - min(f):.1f} |")
        # One-way random effects: the share of the runs' variance that the seed
        # explains (intraclass correlation), from the within-seed variance pooled
        # over seeds and the total variance of the runs.
        w = statistics.mean(within)
        total = statistics.variance(all_f)
        print(
            f"| {rw} | within-seed sd {w**0.5:.1f}, all runs' sd "
            f"{total**0.5:.1f}, seed share {max(0.0, 1 - w / total):.2f} |"
            + " |"
            * len(names)
        )
    print()


def pooled(by_program: dict[str, list[Run]], draws: int = 20000) -> None:
    print("## Every Hard run with the defaults, pooled\n")
    print(
        f"Runs of the programs above taken as draws of one distribution; `P(bars)`: "
        f"the share of {draws} random draws of five runs (without replacement) whose "
        f"mean is >= {BAR:.0f}% and minimum >= mean - {SPREAD:.0f}, the protocol's "
        "two Hard bars (a seeded bootstrap, `random.Random(0)`); sd: over the runs; "
        "half finish: mean and sd of the half-finish iteration.\n"
    )
    print(
        "| formulation | runs | mean | sd | median | under 90% | min "
        "| P(mean >= 90) | P(bars) | half finish |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    rng = random.Random(0)
    pools = {}
    for rw in REWARDS:
        runs = [r for rs in by_program.values() for r in rs if r["reward"] == rw]
        f = [pct(r) for r in runs]
        half = [r["half"] for r in runs]
        pools[rw] = f
        mean_ok = bars_ok = 0
        for _ in range(draws):
            five = rng.sample(f, 5)
            m = statistics.mean(five)
            mean_ok += m >= BAR
            bars_ok += m >= BAR and min(five) >= m - SPREAD
        print(
            f"| {rw} | {len(f)} | {statistics.mean(f):.1f} | {statistics.stdev(f):.1f} "
            f"| {statistics.median(f):.1f} | "
            f"{sum(x < BAR for x in f)} | {min(f):.1f} | {mean_ok / draws:.2f} | "
            f"{bars_ok / draws:.2f} | {statistics.mean(half):.0f} "
            f"({statistics.stdev(half):.0f}) |"
        )
    for rw in ("mamdani", "sugeno"):
        t = stats.mannwhitneyu(pools[rw], pools["nonfuzzy"])
        print(f"\n- {rw} against nonfuzzy: Mann-Whitney p = {t.pvalue:.2g}")
    print()


def what_goes_with_success(by_program: dict[str, list[Run]]) -> None:
    print("## What goes with a Hard run's success\n")
    print(
        "The pooled runs above; Spearman's rho of the final-gate success (average "
        "weights, the mode) with the half-finish iteration, the lap time and the "
        "training's lap share over its last 50 iterations (the stochastic "
        "policy), with its p.\n"
    )
    print("| formulation | runs | half finish | lap s | training lap share, last 50 |")
    print("|---|---|---|---|---|")
    groups = {rw: (rw,) for rw in REWARDS} | {"fuzzy": ("mamdani", "sugeno")}
    for name, rewards in groups.items():
        rs = [r for p in by_program.values() for r in p if r["reward"] in rewards]
        f = [pct(r) for r in rs]
        cells = []
        for x in (
            [r["half"] for r in rs],
            [r["mean_lap_time"] for r in rs],
            [r["tail"] for r in rs],
        ):
            rho = stats.spearmanr(x, f)
            cells.append(f"{rho.statistic:+.2f} (p = {rho.pvalue:.2g})")
        print(f"| {name} | {len(rs)} | {' | '.join(cells)} |")
    print()


def mode_against_sampled(programs: dict[str, list[Run]]) -> None:
    """`replay/sampled.md` (vd_floor10's 20 fuzzy runs at the floor 0 flown in
    MuJoCo's C engine by the 2026-12-23 study's `replay/sampled.py`, 60 episodes
    each): how much the mode gains on the sampled actions, against the run's
    5000-episode final-gate success."""
    path = HERE / "replay" / "sampled.md"
    if not path.exists():
        return
    gain, success = [], []
    for line in path.read_text().splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        reward, _, seed = cells[0].split()[:3]
        mode, sampled = float(cells[1]), float(cells[3])
        run = next(r for r in programs["vd_floor10"]
                   if (r["reward"], r["seed"], r["label"])
                   == (reward, int(seed), "vd_floor=0.0"))  # fmt: skip
        gain.append(mode - sampled)
        success.append(pct(run))
    rho = stats.spearmanr(gain, success)
    low = [g for g, f in zip(gain, success, strict=True) if f < BAR]
    high = [g for g, f in zip(gain, success, strict=True) if f >= BAR]
    print("## The mode against the sampled actions (C engine)\n")
    print(
        f"{len(gain)} fuzzy runs of vd_floor10 (floor 0), `replay/sampled.md`: the "
        f"mode's lap share minus the sampled actions' on the same 60 tracks, against "
        f"the run's 5000-episode final-gate success: Spearman {rho.statistic:+.2f} "
        f"(p = {rho.pvalue:.2g}); the mode gains {statistics.mean(low):+.1f} points "
        f"on average in the {len(low)} runs under {BAR:.0f}% "
        f"({min(low):+.1f} to {max(low):+.1f}) and {statistics.mean(high):+.1f} in "
        f"the other {len(high)} ({min(high):+.1f} to {max(high):+.1f}).\n"
    )


def draw_pooled(by_program: dict[str, list[Run]], path: Path) -> None:
    """Each distinct Hard run of the defaults as a dot (formulation across, final-gate
    success up, one colour a program), the formulation's mean as a bar, the Hard bar
    of 90% as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.4, 4.0), dpi=110)
    jitter = random.Random(0)
    for k, (name, rs) in enumerate(by_program.items()):
        for i, rw in enumerate(REWARDS):
            f = [pct(r) for r in rs if r["reward"] == rw]
            x = [i + jitter.uniform(-0.25, 0.25) for _ in f]
            ax.scatter(x, f, s=18, color=f"C{k}", label=name if i == 0 else None)
    for i, rw in enumerate(REWARDS):
        f = [pct(r) for rs in by_program.values() for r in rs if r["reward"] == rw]
        m = statistics.mean(f)
        ax.hlines(m, i - 0.35, i + 0.35, color="black", lw=2)
        ax.annotate(f"{m:.1f}% ({len(f)} runs)", (i, 52), ha="center", fontsize=8)
    ax.axhline(BAR, color="grey", ls="--", lw=1)
    ax.set_xticks(range(len(REWARDS)), REWARDS)
    ax.set_ylim(50, 100)
    ax.set_ylabel("final-gate success % (5000 episodes)")
    ax.set_title("Hard, the defaults: every distinct run on the H200", fontsize=10)
    ax.legend(
        fontsize=7,
        loc="center left",
        bbox_to_anchor=(1.01, 0.5),
        title="program",
        title_fontsize=7,
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", type=Path, help="draw the pooled runs to FILE")
    args = parser.parse_args()
    programs = {name: runs_of(HERE / name / "hard") for name in ABLATIONS}
    if args.figure:
        draw_pooled(defaults_runs(programs), args.figure)
        return
    ablation_tables(programs)
    same_size_programs()
    by_program = defaults_runs(programs)
    repeats(by_program)
    pooled(by_program)
    what_goes_with_success(by_program)
    mode_against_sampled(programs)


if __name__ == "__main__":
    main()
