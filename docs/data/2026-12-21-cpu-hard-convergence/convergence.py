"""How soon each CPU Hard run of the control-rate screens learned, by formulation.

    python docs/data/2026-12-21-cpu-hard-convergence/convergence.py   (repo root)

The paper's claim is that the fuzzy rewards converge faster than the non-fuzzy one.
The GPU study answers it with the iteration at which half the training episodes first
finish; the CPU runs (256 envs x 64 steps) rarely get there on Hard, so this reads
lower milestones from the training metrics (``metrics*.jsonl.xz``, the stochastic
policy) of every Hard run of the screens listed in the rate figure's FOLDERS
(``../2026-12-21-cpu-rate-per-second/plot.py``), segments of one run (``--from``)
joined by iteration:

- ``gates``: the first iteration at which the centred moving average (half width
  HALF_WINDOW) of ``gates_passed`` reaches GATES_BAR (half the Hard track);
- ``laps``: the same for ``success_rate`` >= LAPS_BAR.

Prints one row per run (None: not reached within the run's iterations) and, per
variant and seed, which formulation got to each milestone first.
"""

from __future__ import annotations

import lzma
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent
GATES_BAR = 4.0
LAPS_BAR = 0.25
HALF_WINDOW = 10
FORMULATIONS = ("nonfuzzy", "mamdani", "sugeno")


def _plot_module():
    spec = importlib.util.spec_from_file_location(
        "rate_plot", DATA / "2026-12-21-cpu-rate-per-second" / "plot.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def curves() -> dict[tuple[str, str, int], dict[int, dict]]:
    """(variant, reward, seed) -> iteration -> metrics row, Hard runs only.

    A (variant, reward, seed, iteration) met in two folders keeps the first
    folder's row and is reported on stderr (two trainings of one seed)."""
    plot = _plot_module()
    out: dict[tuple[str, str, int], dict[int, dict]] = {}
    source: dict[tuple[str, str, int], str] = {}
    for name in plot.FOLDERS:
        for path in sorted((DATA / name).glob("**/metrics*.jsonl.xz")):
            config = json.loads(path.with_name("config.json").read_text())
            if config.get("env", {}).get("scenario", config.get("scenario")) != "hard":
                continue
            which = plot.variant(config.get("env", {}), config["train"])
            if which is None:
                continue
            with lzma.open(path, "rt") as f:
                rows = [json.loads(line) for line in f if line.strip()]
            for row in rows:
                key = (which, row["reward"], int(row["seed"]))
                if source.setdefault(key, name) != name:
                    if row["iteration"] == rows[0]["iteration"]:
                        print(f"skipped {path.relative_to(DATA)}: {key} already "
                              f"read from {source[key]}", file=sys.stderr)  # fmt: skip
                    continue
                out.setdefault(key, {})[int(row["iteration"])] = row
    return out


def first_at(its: np.ndarray, values: np.ndarray, bar: float) -> int | None:
    """First iteration whose centred moving average reaches ``bar`` (NaN, an
    iteration in which no episode ended, is left out of the average)."""
    k = np.ones(2 * HALF_WINDOW + 1)
    ok = np.isfinite(values)
    num = np.convolve(np.where(ok, values, 0.0), k, mode="same")
    den = np.convolve(ok.astype(float), k, mode="same")
    hit = np.nonzero(num >= bar * np.maximum(den, 1.0))[0]
    return int(its[hit[0]]) if hit.size else None


def main() -> int:
    runs = curves()
    table = {}
    print("| variant | run | iterations | gates >= 4 at | laps >= 25% at |")
    print("|---|---|---|---|---|")
    for key in sorted(runs, key=lambda k: (k[0], k[2], FORMULATIONS.index(k[1]))):
        its = np.array(sorted(runs[key]))
        if not np.array_equal(its, np.arange(1, its[-1] + 1)):
            print(f"skipped {key}: iterations not 1..N", file=sys.stderr)
            continue
        gates, laps = (
            np.array([runs[key][i][m] for i in its], dtype=float)  # None -> NaN
            for m in ("gates_passed", "success_rate")
        )
        table[key] = (its[-1], first_at(its, gates, GATES_BAR), first_at(its, laps, LAPS_BAR))
        n, g, lap = table[key]
        print(f"| {key[0]} | {key[1]} {key[2]} | {n} | {g} | {lap} |")
    print()
    print("| variant | seed | first to gates >= 4 | first to laps >= 25% |")
    print("|---|---|---|---|")
    for which, seed in sorted({(k[0], k[2]) for k in table}):
        mine = {f: table[(which, f, seed)] for f in FORMULATIONS if (which, f, seed) in table}
        if len(mine) < len(FORMULATIONS):
            continue
        cells = []
        for col in (1, 2):
            reached = {f: v[col] for f, v in mine.items() if v[col] is not None}
            if not reached:
                cells.append(f"none by {min(v[0] for v in mine.values())}")
                continue
            best = min(reached.values())
            cells.append(", ".join(f for f, v in reached.items() if v == best) + f" ({best})")
        print(f"| {which} | {seed} | {cells[0]} | {cells[1]} |")
    print()
    print("| variant | formulation | runs | gates >= 4: reached, median | "
          "laps >= 25%: reached, median |")  # fmt: skip
    print("|---|---|---|---|---|")
    for which in sorted({k[0] for k in table}):
        for f in FORMULATIONS:
            mine = [v for k, v in table.items() if k[0] == which and k[1] == f]
            if not mine:
                continue
            cells = []
            for col in (1, 2):
                got = [v[col] for v in mine if v[col] is not None]
                median = f"{np.median(got):.0f}" if got else "-"
                cells.append(f"{len(got)} of {len(mine)}, {median}")
            print(f"| {which} | {f} | {len(mine)} | {cells[0]} | {cells[1]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
