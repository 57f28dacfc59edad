"""Cost of the kl_normalizer_feature attribution: one PPO iteration of the racing env
with and without it, jitted, alternated in one process (best of N each)."""
import sys, time, jax, jax.numpy as jnp
from fars_jax.env import AutoReset, make
from fars_jax.ppo.config import preset
from fars_jax.ppo.loss import policy_kl
from fars_jax.ppo.train import Trainer

class WithoutFeatureKL(Trainer):
    def _policy_shift(self, state, data, params, normalizer):
        sub = data.observation[: self.config.minibatch_envs]
        old = data.extras["policy_extras"]["distribution_params"][: self.config.minibatch_envs]
        apply = self.networks.policy_network.apply
        z = jnp.zeros((), jnp.float32)
        return {"kl_iteration": policy_kl(self.networks, apply(normalizer, params.policy, sub), old),
                "kl_normalizer": policy_kl(self.networks, apply(normalizer, state.params.policy, sub), old),
                "kl_normalizer_feature": z, "kl_normalizer_feature_kl": z}

name = sys.argv[1] if len(sys.argv) > 1 else "cpu"
reps = int(sys.argv[2]) if len(sys.argv) > 2 else 5
cfg = preset(name)
env = make("easy", "mamdani")
fns = {}
for label, cls in (("with", Trainer), ("without", WithoutFeatureKL)):
    tr = cls(cfg, env, train_wrapper=AutoReset)
    st = tr.init(jax.random.PRNGKey(0), 1)
    f = jax.jit(tr.iteration)
    st, m = f(st); jax.block_until_ready(m)
    fns[label] = (f, st)
times = {k: [] for k in fns}
for _ in range(reps):
    for label, (f, st) in fns.items():
        t = time.perf_counter(); out = f(st); jax.block_until_ready(out); times[label].append(time.perf_counter() - t)
b = {k: min(v) for k, v in times.items()}
print(f"preset {name}, {cfg.num_envs} envs x {cfg.horizon} steps, minibatch {cfg.minibatch_envs} envs, device {jax.devices()[0].device_kind}")
print(f"iteration with the feature attribution {1e3*b['with']:.1f} ms, without {1e3*b['without']:.1f} ms, ratio {b['with']/b['without']:.3f} (best of {reps})")
