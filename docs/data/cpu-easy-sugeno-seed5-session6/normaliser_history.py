"""The normaliser's per-feature std across kept checkpoints of a 1-run folder."""
import sys, numpy as np
from pathlib import Path
from fars_jax.env import observation_feature_names
from fars_jax.ppo.run import load_run
from fars_jax.ppo.checkpoint import Checkpoints, select_run
names = observation_feature_names()
d = Path(sys.argv[1])
its = Checkpoints(d / "checkpoints").iterations()
stds, means = [], []
for it in its:
    st = select_run(load_run(d, it).states, 0)
    stds.append(np.asarray(st.normalizer.std)); means.append(np.asarray(st.normalizer.mean))
stds = np.array(stds)
print("iterations", its)
order = np.argsort(stds[-1] / stds[0])
for j in order[:10]:
    print(f"{names[j]:22s} std " + " ".join(f"{v:.3g}" for v in stds[:, j]) + f"   mean " + " ".join(f"{v:.3g}" for v in np.array(means)[:, j]))
