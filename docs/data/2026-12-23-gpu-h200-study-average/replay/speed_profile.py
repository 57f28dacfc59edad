"""How fast exported Hard policies fly on the last metres before each gate, flown in
MuJoCo's C engine on fars-eval's tracks (`fars_jax.replay`): per policy, the mean
speed (m/s) of the control steps spent on the active gate's entry side at a distance
from its centre in each band of BANDS (m); the band [0, 0.5) is the passage itself.
The fuzzy system's "near" is full below 0.5 m and gone by 1.5 m.

    python speed_profile.py EPISODES POLICY.npz [POLICY.npz ...] > speed_profile.md
"""

from __future__ import annotations

import sys

import numpy as np

from fars_jax.export import read_metadata
from fars_jax.replay import replay

BANDS = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0)


def band_speeds(flights) -> np.ndarray:
    """Mean speed in each band of BANDS over the flights' racing steps on the
    active gate's entry side, (len(BANDS) - 1,); NaN where no step fell."""
    sums, counts = np.zeros(len(BANDS) - 1), np.zeros(len(BANDS) - 1)
    for f in flights:
        track, q = f.track, f.qpos[:, :3]
        speed = np.linalg.norm(np.diff(q, axis=0), axis=1) / 0.01  # 10 ms steps
        racing = f.gates[:-1] < track.num_gates
        k = np.minimum(f.gates[:-1], track.num_gates - 1)
        rel = q[:-1] - track.gate_pos[k]
        entry_side = np.einsum("ij,ij->i", rel, track.gate_normal[k]) < 0
        keep = racing & entry_side
        band = np.digitize(np.linalg.norm(rel, axis=1)[keep], BANDS) - 1
        inside = (band >= 0) & (band < len(BANDS) - 1)
        np.add.at(sums, band[inside], speed[keep][inside])
        np.add.at(counts, band[inside], 1)
    return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def main() -> None:
    episodes, paths = int(sys.argv[1]), sys.argv[2:]
    bands = [f"{a:g}-{b:g} m" for a, b in zip(BANDS[:-1], BANDS[1:], strict=True)]
    print(f"| policy | {' | '.join(bands)} |")
    print("|---|" + "---|" * len(bands))
    for path in paths:
        meta = read_metadata(path)
        flights, _ = replay(path, episodes=episodes, eval_episodes=5000)
        speeds = " | ".join(f"{v:.2f}" for v in band_speeds(flights))
        print(f"| {meta['reward']} seed {meta['seed']} ({meta['weights']} weights) "
              f"| {speeds} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
