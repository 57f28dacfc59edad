"""Continue a run from a checkpoint for K iterations under a config variant; print
every iteration's key metrics (the checkpoint's own key stream, so the base variant
reproduces the logged run)."""
import dataclasses, json, sys, jax
from pathlib import Path
from fars_jax.env import AutoReset
from fars_jax.ppo.run import load_run
from fars_jax.ppo.checkpoint import select_run
from fars_jax.ppo.config import parse_overrides
from fars_jax.ppo.train import Trainer
run_dir, it, k = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
ENV_OVERRIDES = dict(a.split("=", 1) for a in sys.argv[4:] if a.startswith("vd_"))
overrides = parse_overrides([a for a in sys.argv[4:] if not a.startswith("vd_")])
loaded = load_run(run_dir, it)
st = select_run(loaded.states, 0)
if "learning_rate" in overrides:
    st = st.replace(learning_rate=jax.numpy.float32(overrides["learning_rate"]))
cfg = dataclasses.replace(loaded.spec.train, **overrides)
from fars_jax.env import make
env = make(loaded.spec.scenario, loaded.spec.rewards[0], **{**loaded.spec.env_overrides, **ENV_OVERRIDES})
tr = Trainer(cfg, env, train_wrapper=AutoReset)
step = jax.jit(tr.iteration)
for i in range(k):
    st, m = step(st)
    m = {key: float(v) for key, v in jax.device_get(m).items()}
    print(json.dumps({"iteration": it + i + 1, "variant": " ".join(sys.argv[4:]) or "base",
                      **{key: round(m[key], 5) for key in ("learning_rate", "kl", "kl_iteration", "kl_normalizer",
                      "gates_passed", "success", "collision", "episode_length", "episode_return", "loss/entropy")}}), flush=True)
