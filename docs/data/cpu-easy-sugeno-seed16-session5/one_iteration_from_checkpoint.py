"""One iteration from each checkpoint: kl (update), kl_normalizer, kl_iteration."""
import sys, jax, numpy as np
from pathlib import Path
from fars_jax.ppo.run import load_run
from fars_jax.ppo.checkpoint import select_run
run_dir = Path(sys.argv[1])
its = [int(x) for x in sys.argv[2].split(",")]
step = None
for it in its:
    lr = load_run(run_dir, it)
    st = select_run(lr.states, 0)
    if step is None:
        step = jax.jit(lr.trainer.iteration)
    _, m = step(st)
    m = jax.device_get(m)
    print(f"it {it}: lr_in {float(st.learning_rate):.2e} lr_out {float(m['learning_rate']):.2e} kl {float(m['kl']):.4f} "
          f"kl_normalizer {float(m['kl_normalizer']):.4f} kl_iteration {float(m['kl_iteration']):.4f} "
          f"gates {float(m['gates_passed']):.2f} len {float(m['episode_length']):.0f}", flush=True)
