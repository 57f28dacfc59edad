"""Where exported Hard policies pass and hit the gates, flown in MuJoCo's C engine on
fars-eval's tracks (`fars_jax.replay`): per policy, over its gate passages, the
crossing point's height above the gate centre and its sideways offset (in units of
the opening's half side), the speed and the tilt (the body's z axis from vertical);
over its crashes, the height of the drone above the active gate's centre at the
contact, the horizontal distance to it and the tilt.

    python passages.py EPISODES POLICY.npz [POLICY.npz ...] > passages.md
"""

from __future__ import annotations

import statistics
import sys

import numpy as np

from fars_jax.export import read_metadata
from fars_jax.replay import replay


def tilt(quat: np.ndarray) -> float:
    """Degrees between the body's z axis and the world's (quat: w, x, y, z)."""
    _, x, y, _ = quat
    return float(np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1, 1))))


def passages(flight) -> list[tuple[float, float, float, float]]:
    """(height, sideways, speed, tilt) of each gate passage: the crossing point of
    the step that passed the gate, relative to its centre, in half sides; speed in
    m/s; tilt in degrees after the step."""
    track, out = flight.track, []
    half = track.gate_radius
    steps = np.flatnonzero(np.diff(flight.gates) > 0)  # step t -> t + 1 passed
    for t in steps:
        k = int(flight.gates[t])  # the gate passed
        g, n = track.gate_pos[k], track.gate_normal[k]
        lateral = np.array([-n[1], n[0], 0.0])
        a, b = flight.qpos[t, :3], flight.qpos[t + 1, :3]
        s_a, s_b = np.dot(a - g, n), np.dot(b - g, n)
        cross = a + s_a / (s_a - s_b) * (b - a)
        speed = np.linalg.norm(b - a) / 0.01  # one control step of 10 ms
        out.append(((cross[2] - g[2]) / half, np.dot(cross - g, lateral) / half,
                    speed, tilt(flight.qpos[t + 1, 3:7])))  # fmt: skip
    return out


def crash(flight) -> tuple[float, float, float] | None:
    """(height above, horizontal distance to) the active gate's centre at a crash,
    and the tilt then."""
    if not flight.collision:
        return None
    k = min(int(flight.gates[-1]), flight.track.num_gates - 1)
    g, p = flight.track.gate_pos[k], flight.qpos[-1, :3]
    return p[2] - g[2], float(np.linalg.norm((p - g)[:2])), tilt(flight.qpos[-1, 3:7])


def main() -> None:
    episodes, paths = int(sys.argv[1]), sys.argv[2:]
    print("| policy | passages | height at passage, half sides: mean [p10, p90] "
          "| sideways | speed m/s | tilt deg | crashes | crash height above the "
          "gate, m: median | crash distance, m: median | crash tilt deg: median "
          "|")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for path in paths:
        meta = read_metadata(path)
        flights, _ = replay(path, episodes=episodes, eval_episodes=5000)
        rows = [x for f in flights for x in passages(f)]
        h, s, v, a = (np.array(c) for c in zip(*rows, strict=True))
        hits = [c for f in flights if (c := crash(f)) is not None]
        name = f"{meta['reward']} seed {meta['seed']} ({meta['weights']} weights)"
        crash_cols = (
            f"{statistics.median(c[0] for c in hits):+.2f} | "
            f"{statistics.median(c[1] for c in hits):.2f} | "
            f"{statistics.median(c[2] for c in hits):.0f}"
            if hits else "- | - | -"
        )  # fmt: skip
        print(
            f"| {name} | {len(rows)} | {h.mean():+.2f} [{np.percentile(h, 10):+.2f}, "
            f"{np.percentile(h, 90):+.2f}] | {np.abs(s).mean():.2f} | {v.mean():.2f} | "
            f"{a.mean():.0f} | {len(hits)} of {len(flights)} | {crash_cols} |"
        )


if __name__ == "__main__":
    main()
