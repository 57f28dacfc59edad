"""A sweep's cells beside its same-program control, or beside the same runs at an
earlier iteration (--against), seed by seed.

A lever is judged against a control trained in the same program (docs/RESULTS.md,
finding 22: the same seed in a program of another size is another run). This reads
the ``runs.json`` that :mod:`experiments.paper` writes for a folder whose runs
sweep variants, and prints, for every formulation and every cell that is not the
control, the final-gate success per seed, how many seeds it is higher and lower in
than the control's run of the same seed, the mean difference and an exact two-sided
sign test; with the half-finish iteration, the training lap share and the policy's
std over the last iterations (:mod:`experiments.run_outcomes`).

    python -m experiments.paired RESULTS/ablations/noise_fall10 \
        --control "noise_final=1.0,entropy_final=0.01"

``--against OTHER`` pairs every cell instead with the same cell of another folder's
``runs.json``: the same runs at an earlier iteration, where ``OTHER`` is the folder
they were branched from (``fars-train --from``; the GPU job's
``extend_ablation:NAME:ITERS``), so each run is its own control.

    python -m experiments.paired RESULTS/ablations/defaults10_800 \
        --against RESULTS/ablations/defaults10
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

BAR = 0.9
"""Hard's bar of the issue "Fuzzy rewards that race" (final-gate success): a run
under it is counted."""

Cells = dict[tuple[str, str, str], dict[int, Mapping[str, Any]]]


def cells_of(rows: Sequence[Mapping[str, Any]]) -> Cells:
    """(scenario, formulation, variant label) -> seed -> run row (runs.json names a
    swept run by its group, `run_group`)."""
    from fars_jax.ppo.evaluate import split_run_group

    cells: Cells = {}
    for row in rows:
        reward, label = split_run_group(row["reward"])
        cells.setdefault((row["scenario"], reward, label), {})[int(row["seed"])] = row
    return cells


def sign_test(higher: int, lower: int) -> float:
    """Exact two-sided sign test of ``higher`` against ``lower`` (ties dropped)."""
    n = higher + lower
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(higher, lower) + 1)) / 2**n
    return min(1.0, 2 * tail)


def _mean(values: Sequence[float | None], fmt: str) -> str:
    known = [v for v in values if v is not None]
    return format(statistics.mean(known), fmt) if known else "-"


def paired_table(
    rows: Sequence[Mapping[str, Any]],
    control: str | None = None,
    against: Sequence[Mapping[str, Any]] | None = None,
) -> str:
    """Markdown: a line per (scenario, formulation, cell), each cell beside its
    reference: the ``control`` cell of the same formulation (its line first), or,
    with ``against`` (another folder's runs.json rows), the same cell there.

    Raises:
        ValueError: neither or both of ``control`` and ``against``; ``control`` is
        not a variant label of ``rows`` (the message lists them); a cell is not in
        ``against``; or a cell's seeds are not its reference's.
    """
    if (control is None) == (against is None):
        raise ValueError("give either a control cell or the rows to pair against")
    cells = cells_of(rows)
    labels = sorted({label for _, _, label in cells})
    if control is not None and control not in labels:
        raise ValueError(
            f"--control {control!r} is not a variant of this folder; its variants: "
            + ", ".join(repr(x) for x in labels)
        )
    others: Cells = {}
    if against is not None:
        others = cells_of(against)
        missing = sorted(set(cells) - set(others))
        if missing:
            scenario, reward, label = missing[0]
            raise ValueError(
                f"{scenario} {reward} [{label}] is not a cell of the --against "
                f"folder (its cells: "
                f"{', '.join(f'{r} [{x}]' for _, r, x in sorted(others))})"
            )
    name = "control" if against is None else "--against"
    lines = [
        "| scenario | formulation | cell | final-gate % per seed | mean [min, max] "
        f"| under {BAR:.0%} | vs {name}: higher / lower, mean diff, sign test p "
        "| half finish (mean) | lap share, last its | policy std, last its |",
        "|" + "---|" * 10,
    ]
    for (scenario, reward, label), runs in sorted(
        cells.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] != control)
    ):
        if against is None:
            reference = cells.get((scenario, reward, control))
            if reference is None:
                continue  # a formulation without the control cannot be paired
        else:
            reference = others[(scenario, reward, label)]
        seeds = sorted(runs)
        if seeds != sorted(reference):
            raise ValueError(
                f"{reward} [{label}] has seeds {seeds}, its {name} "
                f"{sorted(reference)}: a paired table needs the same seeds"
            )
        pct = [100 * runs[s]["final_gate_success"] for s in seeds]
        base = [100 * reference[s]["final_gate_success"] for s in seeds]
        diff = [p - b for p, b in zip(pct, base, strict=True)]
        if against is None and label == control:
            versus = "(control)"
        else:
            hi, lo = sum(d > 0 for d in diff), sum(d < 0 for d in diff)
            p = sign_test(hi, lo)
            versus = f"{hi} / {lo}, {statistics.mean(diff):+.1f}, p = {p:.2f}"
        half = [runs[s].get("half_finish_iteration") for s in seeds]
        half_text = ", ".join("-" if h is None else str(h) for h in half)
        tail = [runs[s].get("tail_success_rate") for s in seeds]
        std = [runs[s].get("tail_policy_std") for s in seeds]
        lines.append(
            f"| {scenario} | {reward} | {label} | "
            f"{', '.join(f'{x:.1f}' for x in pct)} | **{statistics.mean(pct):.1f}** "
            f"[{min(pct):.1f}, {max(pct):.1f}] | {sum(x < 100 * BAR for x in pct)} | "
            f"{versus} | {half_text} ({_mean(half, '.0f')}) | "
            f"{_mean([None if t is None else 100 * t for t in tail], '.1f')}% | "
            f"{_mean(std, '.3f')} |"
        )
    return "\n".join(lines) + "\n"


def _runs_of(folder: Path) -> list[Mapping[str, Any]] | None:
    """A folder's runs.json rows, or None (an error printed) when it has none."""
    path = folder / "runs.json"
    if not path.is_file():
        print(
            f"error: {path} not found: run python -m experiments.paper --results "
            f"{folder} first (it writes runs.json)",
            file=sys.stderr,
        )
        return None
    return json.loads(path.read_text())["runs"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.paired", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("results", type=Path, help="a folder with runs.json")
    reference = parser.add_mutually_exclusive_group(required=True)
    reference.add_argument(
        "--control",
        help='the control cell\'s variant label, e.g. "vd_floor=0.0"',
    )
    reference.add_argument(
        "--against",
        type=Path,
        metavar="OTHER",
        help="pair each cell with the same cell of OTHER's runs.json (the same "
        "runs at an earlier iteration: the folder they were branched from)",
    )
    args = parser.parse_args(argv)
    rows = _runs_of(args.results)
    if rows is None:
        return 2
    against = None
    if args.against is not None:
        against = _runs_of(args.against)
        if against is None:
            return 2
    try:
        print(paired_table(rows, args.control, against), end="")
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
