"""The fuzzy runs of the session-6 sweep against iteration, coloured by outcome
(run from the repo root; writes docs/img/gpu_fuzzy_failure_modes.png):
    PYTHONPATH=. python docs/data/gpu-h200-2026-12-13-session6/failure_modes.py"""

import lzma
import json
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from experiments.run_outcomes import run_rows  # noqa: E402

HERE = pathlib.Path(__file__).parent
ROOT = HERE.parents[2]
SCENARIOS = ("easy", "medium", "hard")
COLOUR = {"races": "tab:green", "parked": "tab:orange", "crashes": "tab:red"}
VD_PER_STEP_AT_R1 = 5 * 0.01  # reward/vd = w_vd * R * dt

evals, metrics = {}, {}
for s in SCENARIOS:
    with open(HERE / s / "eval.json") as f:
        evals[s] = json.load(f)
    with lzma.open(HERE / s / "metrics.jsonl.xz", "rt") as f:
        metrics[s] = [json.loads(line) for line in f]
outcome = {(r["scenario"], r["reward"], r["seed"]): r["outcome"] for r in run_rows(evals, metrics)}

panels = [
    ("episode_return", "episode return", "linear"),
    ("R", "fuzzy R collected per step", "linear"),
    ("policy_std", "action std", "linear"),
    ("learning_rate", "learning rate", "log"),
    ("kl_iteration", "kl_iteration (crashes: solid)\nkl_normalizer (crashes: dotted)", "log"),
]
fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6))
for s in SCENARIOS:
    runs = {}
    for m in metrics[s]:
        if m["reward"] != "nonfuzzy":
            runs.setdefault((m["reward"], m["seed"]), []).append(m)
    for (reward, seed), rows in runs.items():
        label = outcome[(s, reward, seed)]
        c = COLOUR.get(label, "grey")
        it = np.array([m["iteration"] for m in rows])
        for ax, (key, title, scale) in zip(axes, panels, strict=True):
            if key == "R":
                y = np.array([m["reward/vd"] for m in rows]) / VD_PER_STEP_AT_R1
            else:
                y = np.array([np.nan if m.get(key) is None else m[key] for m in rows])
            if key == "kl_iteration" and label != "crashes":
                ax.plot(it, y, color=c, lw=0.5, alpha=0.25)
                continue
            ax.plot(it, y, color=c, lw=1.2 if label == "crashes" else 0.7, alpha=0.8)
            if key == "kl_iteration":
                kln = np.array([m["kl_normalizer"] for m in rows])
                ax.plot(it, kln, color=c, lw=1.0, ls=":")
            ax.set_yscale(scale)
            ax.set_title(title, fontsize=10)
            ax.set_xlabel("iteration")
for label, c in COLOUR.items():
    axes[0].plot([], [], color=c, label=label)
axes[0].legend(title="30 fuzzy runs", fontsize=8)
fig.suptitle("H200 sweep, all scenarios: the fuzzy runs by outcome", fontsize=11)
fig.tight_layout()
fig.savefig(ROOT / "docs/img/gpu_fuzzy_failure_modes.png", dpi=110)
print("wrote docs/img/gpu_fuzzy_failure_modes.png")
