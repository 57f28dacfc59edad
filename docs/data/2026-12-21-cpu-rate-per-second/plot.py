"""The held action against 100 Hz on CPU, by iterations and by seconds flown.

    python docs/data/2026-12-21-cpu-rate-per-second/plot.py   (repo root; matplotlib)

Reads every mode evaluation (``eval.json``: ``policy`` "mode", or none in older
files) of the CPU control-rate screens in FOLDERS, with the ``config.json`` beside
it, and draws each run's final-gate success against the iteration (left) and
against the seconds each env has flown (right: iteration x horizon x control
period; 50 Hz flies twice 100 Hz's seconds an iteration). 50 Hz with its own
horizons is in the table only. Writes ``docs/img/2026-12-21-cpu-rate-per-second.png``
and prints the points as a table (``points.md`` beside this file holds it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.lines import Line2D

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "docs" / "data"
FOLDERS = [
    "2026-12-17-cpu-hard-50hz",
    "2026-12-18-cpu-hard-fuzzy-50hz",
    "2026-12-21-cpu-hard-50hz-short-horizon",
    "2026-12-21-cpu-hard-held-action-seed1",
    "2026-12-21-cpu-hard-held-action-seed2",
    "2026-12-21-cpu-hard-100hz-seed2",
    "2026-12-21-cpu-hard-100hz-seed1",
    "2026-12-21-cpu-hard-seed3-rate",
    "2026-12-21-cpu-hard-seed4-rate",
    "2026-12-21-cpu-hard-seed5-rate",
    "2026-12-20-cpu-medium-rate-seeds23",
    "2026-12-21-cpu-medium-held-action-seed2",
    "2026-12-21-cpu-medium-held-action-seed3",
    "2026-12-20-cpu-easy-rate-seeds23",
    "2026-12-21-cpu-easy-held-action-seed2",
    "2026-12-21-cpu-easy-held-action-seed3",
]
SCENARIOS = ("easy", "medium", "hard")
COLOURS = {"100 Hz": "#4C72B0", "held action": "#C44E52"}  # the figure's variants
MARKERS = {"nonfuzzy": "o", "mamdani": "s", "sugeno": "^"}
PHYSICS_DT = 0.01  # s, the env's MuJoCo timestep


def variant(env: dict, train: dict) -> str | None:
    """The screen's name for a config: 100 Hz, 50 Hz or the held action (defaults
    otherwise; None for anything else)."""
    decimation = env.get("decimation", 1)
    if decimation == 1 and train["discount"] == 0.99:
        return "100 Hz"
    if decimation == 2 and train["discount"] == 0.98:
        return "held action"
    if decimation == 2 and train["discount"] == 0.99:
        return "50 Hz"  # in the table, not in the figure
    return None


def points() -> list[dict]:
    """One dict per (run, evaluated checkpoint) of FOLDERS and their subfolders."""
    out = []
    for name in FOLDERS:
        top = DATA / name
        if not top.exists():
            print(f"skipped (not there): {name}", file=sys.stderr)
            continue
        for path in sorted(top.glob("**/eval.json")):
            config_path = path.with_name("config.json")
            if not config_path.exists():
                continue
            config = json.loads(config_path.read_text())
            which = variant(config.get("env", {}), config["train"])
            if which is None:
                continue
            ev = json.loads(path.read_text())
            assert ev.get("policy", "mode") == "mode", path  # older files: mode
            period = config.get("env", {}).get("decimation", 1) * PHYSICS_DT
            for run in ev["runs"]:
                out.append(
                    {
                        "scenario": ev["scenario"],
                        "variant": which,
                        "reward": run["reward"],
                        "seed": run["seed"],
                        "iteration": ev["iteration"],
                        "seconds": ev["iteration"]
                        * config["train"]["horizon"]
                        * period,
                        "laps": 100.0 * run["final_gate_success"],
                    }
                )
    return out


def figure(pts: list[dict]) -> Figure:
    """Rows: scenarios; columns: x = iteration, x = seconds flown per env."""
    fig = Figure(figsize=(10, 9), layout="constrained")
    axes = fig.subplots(len(SCENARIOS), 2, squeeze=False)
    for r, scenario in enumerate(SCENARIOS):
        mine = [p for p in pts if p["scenario"] == scenario]
        runs = sorted({(p["variant"], p["reward"], p["seed"]) for p in mine
                       if p["variant"] in COLOURS})  # fmt: skip
        for c, (x, label) in enumerate(
            [("iteration", "iteration"), ("seconds", "seconds flown per env")]
        ):
            ax = axes[r, c]
            for which, reward, seed in runs:
                line = sorted(
                    (p[x], p["laps"])
                    for p in mine
                    if (p["variant"], p["reward"], p["seed"]) == (which, reward, seed)
                )
                ax.plot(
                    [a for a, _ in line],
                    [b for _, b in line],
                    color=COLOURS[which],
                    marker=MARKERS[reward],
                    alpha=0.8,
                )
            ax.set_title(f"{scenario}: mode's laps against {label}")
            ax.set_xlabel(label)
            ax.set_ylabel("final-gate success %")
            ax.set_ylim(-3, 103)
            ax.grid(alpha=0.3)
    # one legend: colour = control, marker = formulation (a line per run and seed)
    handles = [Line2D([], [], color=c, lw=2, label=v) for v, c in COLOURS.items()]
    handles += [
        Line2D([], [], color="grey", marker=m, ls="", label=f)
        for f, m in MARKERS.items()
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles))
    return fig


def main() -> int:
    pts = points()
    print("| scenario | variant | run | iteration | seconds flown per env | laps |")
    print("|---|---|---|---|---|---|")
    for p in sorted(
        pts,
        key=lambda p: (
            SCENARIOS.index(p["scenario"]),
            p["variant"],
            p["reward"],
            p["seed"],
            p["iteration"],
        ),
    ):
        print(
            f"| {p['scenario']} | {p['variant']} | {p['reward']} {p['seed']} | "
            f"{p['iteration']} | {p['seconds']:.0f} | {p['laps']:.1f}% |"
        )
    out = ROOT / "docs" / "img" / "2026-12-21-cpu-rate-per-second.png"
    figure(pts).savefig(out, dpi=110)
    print(f"wrote {out.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
