"""The logged iteration after a checkpoint, re-run with kl_stop set (adaptive lr as trained)."""
import dataclasses, sys, jax
from pathlib import Path
from fars_jax.env import AutoReset
from fars_jax.ppo.run import load_run
from fars_jax.ppo.checkpoint import select_run
from fars_jax.ppo.train import Trainer
run_dir = Path(sys.argv[1]); its = [int(x) for x in sys.argv[2].split(",")]
stop = float(sys.argv[3])
for it in its:
    loaded = load_run(run_dir, it)
    st = select_run(loaded.states, 0)
    cfg = dataclasses.replace(loaded.spec.train, kl_stop=stop, kl_target=None); st = st.replace(learning_rate=jax.numpy.float32(float(sys.argv[4])))
    tr = Trainer(cfg, loaded.trainer.env, train_wrapper=AutoReset)
    _, m = jax.jit(tr.iteration)(st)
    m = jax.device_get(m)
    print(f"it {it} kl_stop {stop:g}: lr_out {float(m['learning_rate']):.2e} kl {float(m['kl']):.4f} "
          f"kl_iteration {float(m['kl_iteration']):.4f} sgd_steps {float(m['sgd_steps']):.2f}", flush=True)
