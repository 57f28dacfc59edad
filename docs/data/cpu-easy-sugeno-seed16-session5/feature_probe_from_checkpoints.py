"""One iteration from each checkpoint of a run folder (first run of the folder, the
checkpoint's own key stream): the normaliser's KL and the feature that carries most of it."""
import json, sys, jax
from pathlib import Path
from fars_jax.env import AutoReset, observation_feature_names
from fars_jax.ppo.run import load_run
from fars_jax.ppo.checkpoint import select_run
from fars_jax.ppo.train import Trainer
names = observation_feature_names()
run_dir = Path(sys.argv[1])
for it in [int(a) for a in sys.argv[2:]]:
    loaded = load_run(run_dir, it)
    st = select_run(loaded.states, 0)
    tr = Trainer(loaded.spec.train, loaded.trainer.env, train_wrapper=AutoReset)
    _, m = jax.jit(tr.iteration)(st)
    m = {k: float(v) for k, v in jax.device_get(m).items()}
    j = int(m["kl_normalizer_feature"])
    print(json.dumps({"checkpoint": it, "kl": round(m["kl"], 5), "kl_iteration": round(m["kl_iteration"], 5),
        "kl_normalizer": round(m["kl_normalizer"], 5), "kl_normalizer_feature": j, "feature": names[j],
        "kl_normalizer_feature_kl": round(m["kl_normalizer_feature_kl"], 5),
        "policy_mean_abs": round(m["policy_mean_abs"], 4), "policy_std": round(m["policy_std"], 4)}), flush=True)
