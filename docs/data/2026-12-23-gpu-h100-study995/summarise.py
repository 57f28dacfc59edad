"""The evening's H100 runs side by side: per formulation and scenario the final-gate
success of each seed, mean [min, max], seed std, the mean lap and the iteration at
which half the training episodes first finish (`experiments.run_outcomes`'s
``half_finish_iteration``: the first with ``success_rate >= 0.5``).

    python docs/data/2026-12-23-gpu-h100-study995/summarise.py > summary.md

Sources: each folder's eval.json; ``retreat_half_easy_medium`` has none (its
results.tgz was packed before the evaluation wrote it), so its evaluation is read
from the job log's lines (``eval_lines.txt``: final gate and lap per run, the same
numbers fars-eval wrote).
"""

from __future__ import annotations

import json
import lzma
import re
import statistics
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).parent
SEEDS = (5, 8, 16, 32, 36)
FOLDERS = {  # label -> (training folder, how its runs are named)
    "study (defaults: discount 0.995, retreat 0)": HERE / "study/study",
    "retreat_half (Hard)": HERE / "retreat_half/hard",
    "gaussian (Hard)": HERE / "gaussian/hard",
    "value_norm (Hard)": HERE / "value_norm/hard",
    "retreat 0.5 (Easy, Medium)": HERE / "retreat_half_easy_medium/study",
}
LINE = re.compile(
    r"^(\w+) \[scenario=(\w+)\]\s+(\d+)\s+([\d.]+)%\s+([\d.]+)\s+([\d.]+)%\s+([\d.]+)s"
)


def half_finish(folder: Path) -> dict[tuple[str, int, int], int | None]:
    """(reward, variant, seed) -> first iteration with success_rate >= 0.5."""
    first: dict[tuple[str, int, int], int | None] = defaultdict(lambda: None)
    with lzma.open(folder / "metrics.jsonl.xz", "rt") as f:
        for line in f:
            r = json.loads(line)
            k = (r["reward"], r.get("variant", 0), r["seed"])
            if first[k] is None and r["success_rate"] >= 0.5:
                first[k] = r["iteration"]
    return first


def eval_runs(folder: Path) -> list[dict]:
    """eval.json's runs, or the job log's lines where no eval.json came back."""
    if (folder / "eval.json").exists():
        runs = json.loads((folder / "eval.json").read_text())["runs"]
        scenario = json.loads((folder / "config.json").read_text())["scenario"]
        return [
            {
                "scenario": r.get("scenario", scenario),
                "reward": r["reward"],
                "variant": r.get("variant", 0),
                "label": r.get("variant_label", ""),
                "seed": r["seed"],
                "final": 100 * r["final_gate_success"],
                "lap": r["mean_lap_time"],
            }
            for r in runs
        ]
    cfg = json.loads((folder / "config.json").read_text())
    variant = {(r["reward"], r["seed"], r["sweep"]["scenario"]): r["variant"]
               for r in cfg["runs"]}
    out = []
    for line in (folder.parent / "eval_lines.txt").read_text().splitlines():
        m = LINE.match(line)
        if m:
            reward, sc, seed = m[1], m[2], int(m[3])
            out.append({"scenario": sc, "reward": reward, "seed": seed, "label": "",
                        "variant": variant[(reward, seed, sc)],
                        "final": float(m[4]), "lap": float(m[7])})
    return out


def main() -> None:
    print("| source | scenario | formulation [variant] | final gate % per seed (5, 8, 16, 32, 36) | mean [min, max] | std | lap s | half finish per seed (mean) |")
    print("|---|---|---|---|---|---|---|---|")
    for label, folder in FOLDERS.items():
        hf = half_finish(folder)
        groups = defaultdict(list)
        for r in eval_runs(folder):
            groups[(r["scenario"], r["reward"], r["label"])].append(r)
        for (sc, reward, vlabel), runs in groups.items():
            runs.sort(key=lambda r: SEEDS.index(r["seed"]))
            f = [r["final"] for r in runs]
            laps = [r["lap"] for r in runs if r["lap"] is not None]
            its = [hf[(r["reward"], r["variant"], r["seed"])] for r in runs]
            its_txt = ", ".join("-" if i is None else str(i) for i in its)
            done = [i for i in its if i is not None]
            vl = re.sub(r"scenario=\w+,?", "", vlabel).strip(",")
            name = reward + (f" [{vl}]" if vl else "")
            print(
                f"| {label} | {sc} | {name} | {', '.join(f'{x:.1f}' for x in f)} | "
                f"{statistics.mean(f):.1f} [{min(f):.1f}, {max(f):.1f}] | "
                f"{statistics.pstdev(f):.1f} | {statistics.mean(laps) if laps else float('nan'):.2f} | "
                f"{its_txt} ({statistics.mean(done) if done else float('nan'):.0f}) |"
            )


if __name__ == "__main__":
    main()
