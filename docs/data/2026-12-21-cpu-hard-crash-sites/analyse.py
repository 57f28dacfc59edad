"""How the H200's 1200-iteration Hard policies pass gates and where they crash, in
MuJoCo's C engine (fars_jax.replay) on the first N of fars-eval's 5000 tracks.

python docs/data/2026-12-21-cpu-hard-crash-sites/analyse.py N > table.md

Per policy: crashes; side-bar contacts and how many were on the side where the
previous gate lies (the inside of the zigzag's turn); at each gate pass the angle of
the velocity to the gate's normal, the speed and the offset from the centre (m).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from fars_jax.export import read_metadata
from fars_jax.replay import collision_sites, replay

DATA = Path(__file__).resolve().parents[1] / "2026-12-21-gpu-h200-job"


def gate_frame(track, g):
    c, s = np.cos(track.gate_yaw[g]), np.sin(track.gate_yaw[g])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # local -> world


def analyse(policy: Path, episodes: int) -> dict:
    flights, env = replay(policy, episodes=episodes, seed=1_000_003, eval_episodes=5000)
    dt = env.dt
    angles, speeds, offsets, side, inside = [], [], [], 0, 0
    for f in flights:
        q, gates, tr = f.qpos[:, :3], f.gates, f.track
        for t in np.nonzero(np.diff(gates) > 0)[0]:  # pass between t and t + 1
            g = int(gates[t])
            r = gate_frame(tr, g)
            v = r.T @ ((q[t + 1] - q[t]) / dt)
            lo = r.T @ (0.5 * (q[t] + q[t + 1]) - tr.gate_pos[g])
            angles.append(np.degrees(np.arctan2(np.hypot(v[1], v[2]), abs(v[0]))))
            speeds.append(np.linalg.norm(v))
            offsets.append(np.hypot(lo[1], lo[2]))
        if f.collision and ("left" in f.hit or "right" in f.hit):
            g = min(f.gates_passed, tr.num_gates - 1)
            prev = tr.gate_pos[g - 1] if g > 0 else q[0]
            prev_y = (gate_frame(tr, g).T @ (prev - tr.gate_pos[g]))[1]
            side += 1
            inside += ("left" in f.hit and prev_y > 0) or ("right" in f.hit and prev_y < 0)
    meta = read_metadata(policy)
    return {
        "run": f"{meta['reward']}/seed{meta['seed']}",
        "reward": meta["reward"],
        "episodes": len(flights),
        "laps": float(np.mean([f.lap_steps > 0 for f in flights])),
        "crashes": int(sum(f.collision for f in flights)),
        "side_bar": side,
        "side_bar_inside": int(inside),
        "sites": collision_sites(flights),
        "pass_angle_deg": float(np.mean(angles)),
        "pass_angle_p90_deg": float(np.percentile(angles, 90)),
        "pass_speed": float(np.mean(speeds)),
        "pass_offset_m": float(np.mean(offsets)),
    }


def main() -> None:
    episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    rows = [analyse(DATA / "policies" / "hard_1200" / f"run{i}.npz", episodes)
            for i in range(15)]
    Path(__file__).with_name("rows.json").write_text(json.dumps(rows, indent=1) + "\n")
    print("| run | laps | crashes | side-bar contacts (inside the turn) | pass angle to the normal, mean (p90), deg | pass speed, m/s | pass offset, cm |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['run']} | {r['laps']:.1%} | {r['crashes']} | {r['side_bar']} ({r['side_bar_inside']}) | "
              f"{r['pass_angle_deg']:.1f} ({r['pass_angle_p90_deg']:.1f}) | {r['pass_speed']:.2f} | {100 * r['pass_offset_m']:.1f} |")
    for name in ("nonfuzzy", "mamdani", "sugeno"):
        rs = [r for r in rows if r["reward"] == name]
        side, inside = sum(r["side_bar"] for r in rs), sum(r["side_bar_inside"] for r in rs)
        print(f"| **{name}** | {np.mean([r['laps'] for r in rs]):.1%} | {sum(r['crashes'] for r in rs)} | "
              f"{side} ({inside}) | {np.mean([r['pass_angle_deg'] for r in rs]):.1f} "
              f"({np.mean([r['pass_angle_p90_deg'] for r in rs]):.1f}) | "
              f"{np.mean([r['pass_speed'] for r in rs]):.2f} | {100 * np.mean([r['pass_offset_m'] for r in rs]):.1f} |")


if __name__ == "__main__":
    main()
