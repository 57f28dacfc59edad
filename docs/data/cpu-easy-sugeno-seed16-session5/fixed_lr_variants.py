"""One PPO iteration from a checkpoint at a FIXED lr under config variants: which
term makes the policy move so far per unit lr (kl_iteration)?"""
import dataclasses, sys, jax
from pathlib import Path
from fars_jax.env import AutoReset
from fars_jax.ppo.run import load_run
from fars_jax.ppo.checkpoint import select_run
from fars_jax.ppo.train import Trainer
run_dir = Path(sys.argv[1]); its = [int(x) for x in sys.argv[2].split(",")]
lr = float(sys.argv[3])
variants = {
    "base": {},
    "entropy_cost=0": {"entropy_cost": 0.0},
    "no_grad_clip": {"max_grad_norm": 1e9},
    "value_coef=0": {"value_loss_coef": 0.0},
    "epochs=1,mb=1": {"update_epochs": 1, "num_minibatches": 1},
}
for it in its:
    loaded = load_run(run_dir, it)
    st = select_run(loaded.states, 0).replace(learning_rate=jax.numpy.float32(lr))
    for name, ov in variants.items():
        cfg = dataclasses.replace(loaded.spec.train, kl_target=None, **ov)
        tr = Trainer(cfg, loaded.trainer.env, train_wrapper=AutoReset)
        _, m = jax.jit(tr.iteration)(st)
        m = jax.device_get(m)
        print(f"it {it} lr {lr:g} {name:15s} kl {float(m['kl']):.5f} kl_iteration {float(m['kl_iteration']):.5f} "
              f"kl_norm {float(m['kl_normalizer']):.5f} std {float(m['policy_std']):.3f} ent {float(m['loss/entropy']):+.4f}", flush=True)
