"""Which legs of a Hard course lose the laps: every gate attempt of a folder of Hard
policies in MuJoCo's C engine (fars_jax.replay) on the first N of fars-eval's 5000
tracks, with the leg's geometry and its entry speed.

PYTHONPATH=. JAX_PLATFORMS=cpu python docs/data/2026-12-23-cpu-hard-lost-legs/analyse.py N [ROWS [FOLDER]]
python docs/data/2026-12-23-cpu-hard-lost-legs/analyse.py --tables ROWS

An attempt at gate k is an episode that has passed gates 0..k-1; it is lost if the
episode ends (a collision, on Hard) before passing k. Per attempt: k, the leg's length
in the horizontal plane (from gate k-1, or the start for k = 0), its height change,
the turn (angle from gate k-1's normal to the leg plus from the leg to gate k's
normal), whether gate k-1 lies on gate k's exit side, the speed at the pass of gate
k-1 (0 for k = 0) and what was touched.
FOLDER (default: the H200's hard_1200 policies) is any folder of fars-export policies;
its Hard ones are flown (a study's policies hold every scenario's).
Writes ROWS (default /tmp/attempts.json, one row per attempt: 13 MB for N = 600, so
not committed) and prints the tables of README.md; ``--tables ROWS`` prints them again.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from fars_jax.export import read_metadata
from fars_jax.replay import replay

POLICIES = Path(__file__).resolve().parents[1] / "2026-12-21-gpu-h200-job" / "policies" / "hard_1200"


def leg(track, k: int, start: np.ndarray) -> dict:
    """The geometry of the leg into gate k (from gate k-1, or the start)."""
    g, n = track.gate_pos, track.gate_normal
    prev = g[k - 1] if k > 0 else start
    prev_n = n[k - 1] if k > 0 else n[0]  # the start faces gate 0 along its normal
    d = g[k, :2] - prev[:2]
    length = float(np.linalg.norm(d))
    u = d / max(length, 1e-9)
    angle = lambda a, b: float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))
    return {
        "length": length,
        "dz": float(g[k, 2] - prev[2]),
        "turn": angle(prev_n[:2], u) + angle(u, n[k, :2]),
        "exit_side": bool((prev[:2] - g[k, :2]) @ n[k, :2] > 0),
    }


def attempts(policy: Path, episodes: int) -> list[dict]:
    flights, env = replay(policy, episodes=episodes, seed=1_000_003, eval_episodes=5000)
    meta = read_metadata(policy)
    rows = []
    for e, f in enumerate(flights):
        q, passes = f.qpos[:, :3], np.nonzero(np.diff(f.gates) > 0)[0]
        for k in range(min(f.gates_passed + 1, f.track.num_gates)):
            lost = k == f.gates_passed
            # the speed at the pass of gate k-1 (between steps t and t + 1), m/s
            t = passes[k - 1] if k > 0 else None
            entry = 0.0 if t is None else float(np.linalg.norm(q[t + 1] - q[t]) / env.dt)
            rows.append(
                {
                    "reward": meta["reward"],
                    "seed": int(meta["seed"]),
                    "episode": e,
                    "gate": k,
                    "lost": lost,
                    "end": f.end if lost else "",
                    "hit": f.hit if lost else "",
                    "entry_speed": entry,
                    **leg(f.track, k, f.qpos[0, :3]),
                }
            )
    return rows


def rate(rows: list[dict], counts: bool = True) -> str:
    """Lost % of the attempts, with (lost/attempts) or, without counts, (attempts)."""
    lost = sum(r["lost"] for r in rows)
    share = f"{100 * lost / max(len(rows), 1):.1f}"
    return f"{share} ({lost}/{len(rows)})" if counts else f"{share} ({len(rows)})"


def tables(rows: list[dict]) -> None:
    print("| gate | attempts | lost % | leg length m (mean) | turn deg (mean) | exit side % |")
    print("|---|---|---|---|---|---|")
    for k in sorted({r["gate"] for r in rows}):
        at = [r for r in rows if r["gate"] == k]
        print(
            f"| {k} | {len(at)} | {rate(at)} | {np.mean([r['length'] for r in at]):.2f} | "
            f"{np.mean([r['turn'] for r in at]):.0f} | "
            f"{100 * np.mean([r['exit_side'] for r in at]):.0f} |"
        )
    inner = [r for r in rows if r["gate"] > 0]
    print("\nGates 1-7, lost % by the leg's feature:\n")
    print("| feature | bin | lost % (lost/attempts) |")
    print("|---|---|---|")
    bins = {
        "length": [0, 1.5, 2.0, 2.5, 3.0, 9],
        "turn": [0, 60, 90, 120, 150, 360],
        "dz": [-2, -1.0, -0.25, 0.25, 1.0, 2],
    }
    for name, edges in bins.items():
        for lo, hi in zip(edges[:-1], edges[1:]):
            at = [r for r in inner if lo <= r[name] < hi]
            print(f"| {name} | [{lo}, {hi}) | {rate(at)} |")
    for side in (False, True):
        at = [r for r in inner if r["exit_side"] == side]
        print(f"| exit side | {side} | {rate(at)} |")
    for short in (True, False):
        for k_end in (True, False):
            at = [r for r in inner if (r["length"] < 2.0) == short
                  and (r["gate"] in (1, 7)) == k_end]
            print(f"| leg < 2 m: {short}, gate 1 or 7: {k_end} | | {rate(at)} |")
    lengths = [0, 1.5, 2.0, 2.5, 9]
    for name, edges, of in (
        ("turn deg", [0, 60, 90, 120, 150, 360], lambda r: r["turn"]),
        ("abs(dz) m", [0, 0.25, 0.75, 1.25, 2], lambda r: abs(r["dz"])),
    ):
        cols = list(zip(edges[:-1], edges[1:]))
        print(f"\nGates 1-7, lost % (attempts) by leg length (rows) and {name}:\n")
        print("| length m | " + " | ".join(f"[{a}, {b})" for a, b in cols) + " |")
        print("|---|" + "---|" * len(cols))
        for lo, hi in zip(lengths[:-1], lengths[1:]):
            cells = [
                rate([r for r in inner if lo <= r["length"] < hi and a <= of(r) < b],
                     counts=False)
                for a, b in cols
            ]
            print(f"| [{lo}, {hi}) | " + " | ".join(cells) + " |")
    if all("entry_speed" in r for r in inner):
        print("\nGates 1-7, the speed at the pass of the gate before (m/s, mean) and the "
              "lost % by it, legs under 2 m:\n")
        edges = [0, 3, 3.5, 4, 4.5, 20]
        cols = list(zip(edges[:-1], edges[1:]))
        print("| formulation | entry speed, legs < 2 m | >= 2 m | "
              + " | ".join(f"lost at [{a}, {b}) m/s" for a, b in cols) + " |")
        print("|---|---|---|" + "---|" * len(cols))
        for reward in ("nonfuzzy", "mamdani", "sugeno"):
            mine = [r for r in inner if r["reward"] == reward]
            short = [r for r in mine if r["length"] < 2]
            cells = [rate([r for r in short if a <= r["entry_speed"] < b])
                     for a, b in cols]
            print(f"| {reward} | {np.mean([r['entry_speed'] for r in short]):.2f} | "
                  f"{np.mean([r['entry_speed'] for r in mine if r['length'] >= 2]):.2f} | "
                  + " | ".join(cells) + " |")
    print("\nGates 1-7, lost % on legs under / from 2 m, and what the lost touched:\n")
    print("| formulation | legs < 2 m | legs >= 2 m | lost touching the active gate | "
          "the gate just passed | the floor |")
    print("|---|---|---|---|---|---|")
    for reward in ("nonfuzzy", "mamdani", "sugeno"):
        mine = [r for r in inner if r["reward"] == reward]
        lost = [r for r in mine if r["lost"]]
        touched = lambda k: sum(  # noqa: E731
            r["hit"].startswith(f"gate{r['gate'] + k}_") for r in lost
        )
        print(
            f"| {reward} | {rate([r for r in mine if r['length'] < 2])} | "
            f"{rate([r for r in mine if r['length'] >= 2])} | {touched(0)} | "
            f"{touched(-1)} | {sum(r['hit'] == 'floor' for r in lost)} |"
        )


def main() -> None:
    if sys.argv[1:2] == ["--tables"]:
        tables(json.loads(Path(sys.argv[2]).read_text()))
        return
    episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    out = Path(sys.argv[2] if len(sys.argv) > 2 else "/tmp/attempts.json")
    folder = Path(sys.argv[3]) if len(sys.argv) > 3 else POLICIES
    policies = sorted(folder.glob("run*.npz"), key=lambda f: int(f.stem[3:]))
    hard = [f for f in policies if read_metadata(f)["scenario"] == "hard"]
    rows = [r for f in hard for r in attempts(f, episodes)]
    out.write_text(json.dumps(rows) + "\n")
    tables(rows)


if __name__ == "__main__":
    main()
