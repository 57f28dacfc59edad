"""Continue a 1-run folder from a checkpoint for K iterations under PPOConfig overrides
(the checkpoint's own key stream, so no overrides reproduces the logged run); one JSON
line per iteration."""
import dataclasses, json, sys, jax
from pathlib import Path
from fars_jax.env import AutoReset, observation_feature_names
from fars_jax.ppo.run import load_run
from fars_jax.ppo.checkpoint import select_run
from fars_jax.ppo.config import parse_overrides
from fars_jax.ppo.train import Trainer
names = observation_feature_names()
run_dir, it, k = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
overrides = parse_overrides(sys.argv[4:])
loaded = load_run(run_dir, it)
st = select_run(loaded.states, 0)
cfg = dataclasses.replace(loaded.spec.train, **overrides)
tr = Trainer(cfg, loaded.trainer.env, train_wrapper=AutoReset)
step = jax.jit(tr.iteration)
keys = ("learning_rate", "kl", "kl_iteration", "kl_normalizer", "kl_normalizer_feature_kl",
        "gates_passed", "collision", "episode_length", "episode_return", "policy_std", "policy_mean_abs")
for i in range(k):
    st, m = step(st)
    m = {key: float(v) for key, v in jax.device_get(m).items()}
    row = {"iteration": it + i + 1, "variant": " ".join(sys.argv[4:]) or "base"}
    row.update({key: round(m[key], 5) for key in keys})
    row["feature"] = names[int(m["kl_normalizer_feature"])]
    print(json.dumps(row), flush=True)
