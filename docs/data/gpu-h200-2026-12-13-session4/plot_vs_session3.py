import json, lzma, sys
import matplotlib; matplotlib.use("Agg")
import matplotlib.pyplot as plt
from experiments import figures as fg
old = [json.loads(l) for l in lzma.open("docs/data/gpu-h200-2026-12-13/easy_sweep/metrics.jsonl.xz", "rt")]
new = [json.loads(l) for l in lzma.open("docs/data/gpu-h200-2026-12-13-session4/easy_sweep_to_150/metrics.jsonl.xz", "rt")]
fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True, sharey="row")
for col, reward in enumerate(("nonfuzzy", "mamdani", "sugeno")):
    for row, key in enumerate(("gates_passed", "success_rate")):
        ax = axes[row, col]
        for rows, style, label in ((old, "--", "session 3 code (93efc08)"), (new, "-", "session 4 code (825ac85)")):
            its, vals, seeds = fg.seed_curves(rows, key, reward)
            keep = its <= 150
            for i, s in enumerate(seeds):
                ax.plot(its[keep], vals[i][keep], style, color=fg.PALETTE[reward], lw=1.2,
                        alpha=0.85, label=label if i == 0 else None)
        if row == 0:
            ax.set_title(reward)
        ax.set_ylabel({"gates_passed": "gates passed / episode", "success_rate": "laps completed (fraction)"}[key] if col == 0 else "")
        ax.grid(alpha=0.3)
        if row == 1:
            ax.set_xlabel("iteration")
    axes[0, col].legend(loc="upper left", fontsize=8)
fig.suptitle("Easy, 5 seeds per formulation, H200: the previous sweep (dashed) against this session's code (solid), iterations 1-150")
fig.tight_layout()
fig.savefig("docs/img/gpu_easy_sweep_session3_vs_session4.png", dpi=110)
