"""One seed trained alone and beside another seed (one program each), compared row
by row: which statistics differ, and by how much (max relative difference).

    python docs/data/2026-12-23-cpu-seed-in-two-programs/compare.py > output.txt

Trains two tiny folders under /tmp (Hard, Mamdani, the `cpu` preset at 64 envs x 16
steps x 6 iterations), on the CPU.
"""

import json
import subprocess
import sys

ARGS = ["--scenario", "hard", "--rewards", "mamdani", "--preset", "cpu",
        "--num-envs", "64", "--horizon", "16", "--iterations", "6", "--chunk", "3",
        "--no-progress"]  # fmt: skip
CODE = "import sys; from fars_jax.ppo.cli import train_main; sys.exit(train_main())"


def train(out: str, seeds: str) -> list[dict]:
    subprocess.run([sys.executable, "-c", CODE, *ARGS, "--seeds", seeds, "--out", out],
                   check=True, capture_output=True)  # fmt: skip
    with open(f"{out}/metrics.jsonl") as f:
        return [r for r in map(json.loads, f) if r["seed"] == 0]


alone = train("/tmp/seed0_alone", "0")
beside = train("/tmp/seed0_beside_1", "0,1")
print("iteration | statistics that differ (of those compared) | max relative difference")
for a, b in zip(alone, beside):
    keys = [k for k, v in a.items() if isinstance(v, float) and k != "env_steps_per_s"]
    diff = [k for k in keys if a[k] != b[k]]
    rel = max((abs(a[k] - b[k]) / max(abs(a[k]), 1e-12) for k in diff), default=0.0)
    print(f"{a['iteration']} | {len(diff)} of {len(keys)} | {rel:.1e}")
