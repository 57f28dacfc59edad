"""What the fuzzy progress payment pays the trained Hard policy's flights.

    python docs/data/2026-12-15-gpu-h100-hard/fuzzy_payment.py

Reads the protocol's trajectories.npz (the best Hard run's 4 deterministic flights,
positions every 10 ms) and prints, per fuzzy system: the payment per metre of
approach while racing, vd_progress * R (vd_progress = 4; non-fuzzy's distance
potential pays dist = 2 a metre), and the speed and R within 0.5 m of the active
gate. Distances are to the gate centre (the env's approach distance differs from it
only on a gate's exit side).
"""

from pathlib import Path

import jax.numpy as jnp
import numpy as np

from fars_jax.env.rewards import RewardWeights
from fars_jax.fuzzy import vd_reward

DT = 0.01
data = np.load(Path(__file__).parent / "hard" / "trajectories.npz")
weight = float(RewardWeights().vd_progress)
print(
    f"run {int(data['run_index'])}: {data['run_reward']} seed {int(data['run_seed'])}"
)
for method in ("mamdani", "sugeno"):
    paid, near = [], []
    for i in range(data["pos"].shape[0]):
        p, g = data["pos"][i], data["gates_passed"][i]
        num = int(data["num_gates"])
        k = np.clip(g[:-1], 0, num - 1)  # the gate active during each step
        gate = data["gate_pos"][i][k]
        d0 = np.linalg.norm(p[:-1] - gate, axis=1)
        d1 = np.linalg.norm(p[1:] - gate, axis=1)
        speed = np.linalg.norm(p[1:] - p[:-1], axis=1) / DT
        r = np.asarray(vd_reward(jnp.asarray(d1), jnp.asarray(speed), method=method))
        racing = (g[1:] < num) & (g[1:] == g[:-1])  # no pass on the step
        approach = np.where(racing, np.maximum(d0 - d1, 0.0), 0.0)
        paid.append(weight * (r * approach).sum() / approach.sum())
        close = racing & (d1 < 0.5)
        near.append((speed[close].mean(), r[close].mean()))
    def fmt(values):
        return ", ".join(f"{float(v):.2f}" for v in values)

    near = np.asarray(near)
    print(
        f"{method}: paid per metre of approach {fmt(paid)}; within 0.5 m of the "
        f"gate: speed {fmt(near[:, 0])} m/s, R {fmt(near[:, 1])}"
    )
