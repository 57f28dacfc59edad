"""The mode / mean / sample table of this folder's README from its eval files:
python table.py (in this folder) prints it."""

import json
from pathlib import Path

HERE = Path(__file__).parent
POLICIES = ("mode", "mean", "sample")


def cell(run: dict) -> str:
    return f"{100 * run['final_gate_success']:.1f}% ({run['mean_gates_passed']:.2f})"


def rows() -> list[str]:
    out = []
    for folder in sorted(p for p in HERE.iterdir() if (p / "eval.json").is_file()):
        ev = {
            pol: json.loads((folder / name).read_text())
            for pol, name in zip(POLICIES, ("eval.json", "eval_mean.json", "eval_sample.json"))
        }
        for i, run in enumerate(ev["mode"]["runs"]):
            cells = " | ".join(cell(ev[pol]["runs"][i]) for pol in POLICIES)
            gap = ev["sample"]["runs"][i]["final_gate_success"] - run["final_gate_success"]
            out.append(
                f"| `{folder.name}` | {run['scenario']} | {run['reward']} {run['seed']} "
                f"| {ev['mode']['iteration']} | {cells} | {100 * gap:+.1f} |"
            )
    return out


if __name__ == "__main__":
    print("| folder | scenario | run | iteration | mode | mean | sample | sample - mode (pp) |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows()))
