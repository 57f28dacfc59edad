"""Three Hard programs of two H200 leases (2026-12-24, noon), each run flown with the
moving average of its weights: every ablation's cells per seed beside its
same-program control (`experiments.paired`), then every Hard run trained with the
defaults in any H200 program of 2026-12-23/24 (the pool of
``../2026-12-24-gpu-h200-hard-ablations`` with this folder's three controls
added): the same seed in several programs, and the pooled runs against the Hard
bars.

    python docs/data/2026-12-24-gpu-h200-noise-average/summarise.py > summary.md
    python docs/data/2026-12-24-gpu-h200-noise-average/summarise.py --figure \
        docs/img/2026-12-24-h200-hard-pooled-noon.png   # the pooled runs, drawn

``late_levers10/`` has no ``eval.json`` (the lease ended before its last pack): its
final-gate success per run is read from ``hard/eval_lines.txt`` (the evaluation's
printout, one decimal) and its training statistics from ``hard/metrics.jsonl.xz``
the way ``experiments.run_outcomes.run_rows`` takes them.
"""

from __future__ import annotations

import importlib.util
import json
import lzma
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from experiments.paired import paired_table
from experiments.run_outcomes import MILESTONE, TAIL
from fars_jax.ppo.evaluate import run_group, split_run_group

HERE = Path(__file__).parent
MORNING = HERE.parent / "2026-12-24-gpu-h200-hard-ablations"
# each ablation's same-program control: the defaults (noise factor 1, KL target
# 0.008 constant and bonus 0.01 written out as traced values; decay 0.95)
CONTROL = {
    "noise_fall10": "noise_final=1.0,entropy_final=0.01",
    "late_levers10": "noise_final=1.0,kl_final=0.008,entropy_final=0.01",
    "average_decay": "policy_average=0.95",
}
# fars-eval's per-run line: "mamdani [LABEL]  SEED  FINAL%  GATES  COLLISION%  LAPs"
EVAL_LINE = re.compile(
    r"^(\w+) \[(.+?)\]\s+(\d+)\s+([\d.]+)%\s+([\d.]+)\s+([\d.]+)%\s+([\d.]+)s$"
)


def morning_module() -> Any:
    """The morning folder's summariser (its pool and tables), imported by path."""
    spec = importlib.util.spec_from_file_location("morning", MORNING / "summarise.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def training_stats(folder: Path) -> dict[tuple[str, str, int], dict[str, Any]]:
    """(reward, variant label, seed) -> half-finish iteration, last-TAIL lap share and
    policy std, from a program's metrics.jsonl.xz and config.json."""
    config = json.loads((folder / "config.json").read_text())
    label_of = {r["variant"]: r["variant_label"] for r in config["runs"]}
    curves: dict[tuple[str, str, int], list[Mapping[str, Any]]] = {}
    with lzma.open(folder / "metrics.jsonl.xz", "rt") as f:
        for line in f:
            row = json.loads(line)
            key = (row["reward"], label_of[row["variant"]], int(row["seed"]))
            curves.setdefault(key, []).append(row)
    out = {}
    for key, rows in curves.items():
        rows.sort(key=lambda r: r["iteration"])
        success = np.array([r["success_rate"] for r in rows], float)
        hit = np.nonzero(success >= MILESTONE)[0]
        out[key] = {
            "half_finish_iteration": int(rows[hit[0]]["iteration"])
            if hit.size
            else None,
            "tail_success_rate": float(np.mean(success[-TAIL:])),
            "tail_policy_std": float(np.mean([r["policy_std"] for r in rows[-TAIL:]])),
        }
    return out


def late_levers_rows() -> list[dict[str, Any]]:
    """runs.json-like rows of late_levers10 from its printout and its metrics."""
    folder = HERE / "late_levers10" / "hard"
    stats = training_stats(folder)
    rows = []
    for line in (folder / "eval_lines.txt").read_text().splitlines():
        m = EVAL_LINE.match(line.strip())
        if not m:
            continue  # the header, the summaries
        reward, label, seed, final, gates, _, lap = m.groups()
        rows.append(
            {
                "scenario": "hard",
                "reward": run_group(
                    {"reward": reward, "variant": None, "variant_label": label}
                ),
                "seed": int(seed),
                "final_gate_success": float(final) / 100,
                "mean_gates_passed": float(gates),
                "mean_lap_time": float(lap),
                **stats[(reward, label, int(seed))],
            }
        )
    return rows


def pool_rows(rows: list[dict[str, Any]], label: str) -> list[dict[str, Any]]:
    """The control cell's rows in the morning summariser's form (``reward`` the
    formulation, ``half`` and ``tail`` as it reads them)."""
    out = []
    for r in rows:
        reward, cell = split_run_group(r["reward"])
        if cell != label:
            continue
        out.append(
            {
                **r,
                "reward": reward,
                "label": label,
                "half": r["half_finish_iteration"],
                "tail": r["tail_success_rate"],
            }
        )
    return out


def same_training(morning: Any) -> None:
    """Whether runs that should train alike did, row by row (every statistic at
    every iteration but the timing): average_decay's two decays (the average does
    not feed back), and its 0.95 cell against vd_floor10's floor-0 cell of the
    morning (the defaults, the same seeds, both 40-run programs, different swept
    fields)."""
    decays = morning.training_rows("average_decay", HERE)

    def without(key: tuple, field: str) -> tuple:
        sweep = json.loads(key[2])
        value = sweep.pop(field)
        return value, (key[0], key[1], key[3])

    by_decay: dict[float, dict[tuple, dict]] = {}
    for key, row in decays.items():
        value, rest = without(key, "policy_average")
        by_decay.setdefault(value, {})[rest] = {
            k: v for k, v in row.items() if k != "policy_average"
        }
    a, b = by_decay[0.95], by_decay[0.98]
    same = sum(a[k] == b[k] for k in a)
    floor = {
        rest: row
        for key, row in morning.training_rows("vd_floor10").items()
        for value, rest in [without(key, "vd_floor")]
        if value == 0.0
    }
    shared = [k for k in a if k in floor]
    same_floor = sum(
        all(a[k][f] == floor[k][f] for f in a[k] if f in floor[k]) for k in shared
    )
    print("## Runs that should train alike\n")
    print(
        f"- average_decay's decays 0.95 and 0.98: {same} of {len(a)} rows of training "
        "metrics equal to the bit (the average does not feed back into training: the "
        "two cells are the same runs, scored with two averages of their weights).\n"
        f"- average_decay's 0.95 cell against vd_floor10's floor-0 cell (the defaults, "
        f"the same seeds, two 40-run programs sweeping different fields): {same_floor} "
        f"of {len(shared)} rows equal in every statistic both log. Equal programs "
        "give equal runs; a program that differs in what it sweeps compiles to other "
        "float arithmetic, and the runs part.\n"
    )


def ablation_rows() -> dict[str, list[dict[str, Any]]]:
    """This folder's three ablations' runs.json-like rows, by ablation."""
    rows = {
        name: json.loads((HERE / name / "runs.json").read_text())["runs"]
        for name in ("noise_fall10", "average_decay")
    }
    rows["late_levers10"] = late_levers_rows()
    return rows


def defaults_by_program(
    morning: Any, rows: Mapping[str, list[dict[str, Any]]]
) -> dict[str, list[dict[str, Any]]]:
    """Every distinct Hard run of the defaults in the H200 programs of 2026-12-23/24
    up to this folder, by program: the morning's pool with this folder's three
    controls (``rows``: `ablation_rows`)."""
    programs = {
        name: morning.runs_of(MORNING / name / "hard") for name in morning.ABLATIONS
    }
    by_program = morning.defaults_runs(programs)
    for name, control in CONTROL.items():
        by_program[name] = pool_rows(rows[name], control)
    return by_program


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", type=Path, help="draw the pooled runs to FILE")
    args = parser.parse_args()
    morning = morning_module()
    rows = ablation_rows()
    by_program = defaults_by_program(morning, rows)
    if args.figure:
        morning.draw_pooled(by_program, args.figure)
        return
    print("## Each ablation beside its same-program control\n")
    for name, control in CONTROL.items():
        print(f"### {name}\n")
        print(paired_table(rows[name], control))
    same_training(morning)
    morning.repeats(by_program, "45, 45, 40, 20, 20, 40, 80 and 40")
    morning.pooled(by_program)


if __name__ == "__main__":
    main()
