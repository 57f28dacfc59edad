"""PPO as pure functions of explicit state, built on Brax's PPO components.

The shape is PureJaxRL's: a run is a ``RunState`` pytree, one PPO iteration is a pure
function ``RunState -> RunState``, and many runs (seeds x reward formulations) are one
``jax.vmap`` of it. Iterations run as ``lax.scan`` chunks so the host can log,
checkpoint and show progress between chunks without retracing.

From Brax we take ``make_ppo_networks`` (MLPs + tanh-normal distribution), the
``compute_ppo_loss`` terms (clipped surrogate, GAE recomputed per minibatch with the
current critic; ``fars_jax.ppo.loss`` has them with GAE as a prefix scan instead of a
``T``-step loop), ``running_statistics`` (observation normalisation) and the policy
factory.
Brax's own ``ppo.train`` is not used: it is a Python loop around ``pmap`` that cannot be
vmapped over seeds and does not start on current JAX (``device_put_replicated``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import flax
import jax
import jax.numpy as jnp
import optax
from brax.envs.base import State
from brax.training import distribution, types
from brax.training.acme import running_statistics
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from flax import linen

from fars_jax.ppo.config import PPOConfig, PPOHyper
from fars_jax.ppo.gae import compute_gae
from fars_jax.ppo.loss import (
    own_slice,
    policy_kl,
    ppo_loss,
    scale_policy_noise,
    sharded_sample,
)
from fars_jax.ppo.value_norm import (
    VALUE_METRICS,
    denormalize_value,
    init_value_stats,
    update_value_stats,
)

_ACTIVATION = {
    "elu": linen.elu,
    "relu": linen.relu,
    "swish": linen.swish,
    "tanh": linen.tanh,
}


@flax.struct.dataclass
class RunState:
    """Everything one training run needs to continue exactly where it stopped."""

    params: ppo_losses.PPONetworkParams
    opt_state: optax.OptState
    normalizer: running_statistics.RunningStatisticsState
    value_stats: running_statistics.RunningStatisticsState  # () mean/std of values
    env_state: State  # leaves have a leading (num_envs,) axis
    episode_return: jax.Array  # (num_envs,) running undiscounted return
    episode_length: jax.Array  # (num_envs,) running length in env steps
    learning_rate: jax.Array  # () current (KL-adapted) learning rate
    key: jax.Array  # (2,) uint32 PRNG key
    iteration: jax.Array  # () int32 iterations completed
    reward_index: jax.Array  # () int32 index of the reward formulation
    env_params: Any  # the env's traced parameters (EnvParams; None for envs without)
    hyper: PPOHyper  # the traced PPO scalars
    # an exponential moving average of params.policy (PPOConfig.policy_average; None
    # where the config keeps none, so such runs' states and checkpoints lack it)
    average_policy: Any = None


GRAD_METRICS = ("grad_norm", "grad_norm_policy", "grad_norm_value", "grad_clipped")
"""Per-iteration means over the SGD steps: the global gradient norm before
``max_grad_norm`` clips it, the actor's and the critic's parts of it, and the fraction
of steps it clipped."""

FEATURE_KL_SAMPLES = 512
"""Observations on which ``kl_normalizer_feature`` is computed, evenly spaced over the
minibatch that ``kl_normalizer`` uses: the attribution costs one forward pass per
observation feature (33), so it takes a sample: on the whole minibatch of the ``cpu``
preset (32 envs x 64 steps) it added 16% to a 2-core CPU iteration, on 512 of its
observations 4% (docs/PERFORMANCE.md)."""


def make_networks(config: PPOConfig, env: Any) -> ppo_networks.PPONetworks:
    """Brax PPO networks sized for ``env``: Brax's tanh-normal policy, or rl_games'
    Gaussian with a state-independent std (``policy_distribution="normal"``)."""
    preprocess = (
        functools.partial(
            running_statistics.normalize, max_abs_value=config.obs_norm_clip
        )
        if config.normalize_observations
        else types.identity_observation_preprocessor
    )
    networks = ppo_networks.make_ppo_networks(
        env.observation_size,
        env.action_size,
        preprocess_observations_fn=preprocess,
        policy_hidden_layer_sizes=config.policy_hidden,
        value_hidden_layer_sizes=config.value_hidden,
        activation=_ACTIVATION[config.activation],
    )
    if config.policy_distribution == "normal":  # rl_games' (fars_jax.ppo.gaussian)
        from fars_jax.ppo import gaussian

        return networks.replace(
            policy_network=gaussian.policy_network(
                env.observation_size,
                env.action_size,
                preprocess,
                config.policy_hidden,
                _ACTIVATION[config.activation],
                config.init_action_std,
            ),
            parametric_action_distribution=gaussian.GaussianDistribution(
                env.action_size
            ),
        )
    if config.action_std_scale != 1.0:
        dist = distribution.NormalTanhDistribution(
            event_size=env.action_size, var_scale=config.action_std_scale
        )
        networks = networks.replace(parametric_action_distribution=dist)
    return networks


def linear_schedule(start: Any, final: Any, iteration: jax.Array, iterations: int):
    """``start`` at 0-based ``iteration`` 0, ``final`` at the last of ``iterations``
    (and after), on the straight line between; ``start`` when ``final`` is None.
    ``final == start`` gives ``start`` exactly (the line's slope is 0)."""
    if final is None:
        return start
    done = jnp.clip(iteration / max(iterations - 1, 1), 0.0, 1.0)
    return start + (final - start) * done


def entropy_cost_at(hyper: PPOHyper, iteration: jax.Array, iterations: int):
    """The entropy bonus of 0-based ``iteration`` of a run of ``iterations``:
    ``hyper.entropy_cost``, or with ``entropy_final`` set the straight line from it
    (first iteration) to ``entropy_final`` (last iteration and after)."""
    return linear_schedule(
        hyper.entropy_cost, hyper.entropy_final, iteration, iterations
    )


def kl_target_at(hyper: PPOHyper, iteration: jax.Array, iterations: int):
    """The adaptive lr's KL target at 0-based ``iteration``: ``hyper.kl_target``,
    or with ``kl_final`` set the straight line from it to ``kl_final`` (None when
    the lr is fixed)."""
    if hyper.kl_target is None:
        return None
    return linear_schedule(hyper.kl_target, hyper.kl_final, iteration, iterations)


def noise_scale_at(hyper: PPOHyper, iteration: jax.Array, iterations: int):
    """The factor on the policy's std at 0-based ``iteration``: None without
    ``noise_final``, else the straight line from 1 to ``hyper.noise_final``."""
    if hyper.noise_final is None:
        return None
    return linear_schedule(1.0, hyper.noise_final, iteration, iterations)


def adapt_learning_rate(lr: jax.Array, kl: jax.Array, config: Any) -> jax.Array:
    """rl_games' KL-adaptive schedule: shrink on large KL, grow on small KL.
    ``config``: anything with kl_target, lr_min, lr_max (PPOHyper, PPOConfig)."""
    if config.kl_target is None:
        return lr
    lr = jnp.where(kl > 2.0 * config.kl_target, lr / 1.5, lr)
    lr = jnp.where(kl < 0.5 * config.kl_target, lr * 1.5, lr)
    return jnp.clip(lr, config.lr_min, config.lr_max)


def _scale_last_layer(params: Any, scale: float) -> Any:
    """Scale the kernel of the MLP's last Dense layer (``hidden_<n>``, highest n)."""
    layers = params["params"]
    dense = [name for name in layers if name.startswith("hidden_")]
    last = max(dense, key=lambda name: int(name.split("_")[-1]))
    scaled = {**layers[last], "kernel": layers[last]["kernel"] * scale}
    return {**params, "params": {**layers, last: scaled}}


def _select(flag: jax.Array) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """(a, b) -> a where the traced bool ``flag`` holds, else b (for tree_map)."""
    return lambda a, b: jnp.where(flag, a, b)


def _tree_all_finite(tree: Any) -> jax.Array:
    leaves = [
        jnp.all(jnp.isfinite(x))
        for x in jax.tree_util.tree_leaves(tree)
        if jnp.issubdtype(x.dtype, jnp.floating)
    ]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.array(True)


class Trainer:
    """Static parts of training (config, env, networks, optimiser) and its pure steps.

    Nothing here holds training state: every method maps explicit pytrees to pytrees.
    The environment must follow docs/ARCHITECTURE.md: unbatched ``reset``/``step``,
    ``with_reward(index)`` and ``info["truncation"]``.

    With ``env_axis`` the steps run inside ``shard_map`` with the run's envs split
    over that mesh axis (``fars_jax.ppo.shard_envs``): the env leaves of ``RunState``
    are this device's envs, everything else is replicated, and every reduction over
    envs (gradients, losses, KL, normaliser, rollout statistics) is a collective.
    """

    def __init__(
        self,
        config: PPOConfig,
        env: Any,
        train_wrapper: Callable[[Any], Any] | None = None,
        env_axis: str | None = None,
    ):
        """Args:
        config: hyperparameters.
        env: the (unwrapped) environment; evaluation uses it as it is.
        train_wrapper: applied to ``env.with_reward(i)`` for training rollouts,
            e.g. ``fars_jax.env.AutoReset`` (an env that resets itself needs none).
        env_axis: the mesh axis a run's envs are sharded over (None: not sharded).

        Raises:
            ValueError: ``env_axis`` with ``gae="brax_scan"`` (Brax's loss
            normalises advantages per device).
        """
        if env_axis is not None and config.gae != "prefix_scan":
            raise ValueError(
                f"sharding a run's envs needs gae='prefix_scan', got {config.gae!r}"
            )
        self.config = config
        self.env_axis = env_axis
        self.env = env
        self.train_wrapper = train_wrapper or (lambda e: e)
        self.networks = make_networks(config, env)
        self.optimizer = optax.chain(
            optax.clip_by_global_norm(config.max_grad_norm), optax.scale_by_adam()
        )
        self._make_policy = ppo_networks.make_inference_fn(self.networks)
        # The bounds loss of rl_games' Gaussian (prefix_scan's loss only: validated)
        normal = config.policy_distribution == "normal" and config.bounds_loss_coef > 0
        self._bounds = {"bounds_loss_coef": config.bounds_loss_coef} if normal else {}

    # -- construction ------------------------------------------------------------------
    def init(
        self,
        key: jax.Array,
        reward_index: jax.Array | int,
        env_params: Any = None,
        hyper: PPOHyper | None = None,
    ) -> RunState:
        """Fresh run state for one (key, reward formulation, env parameters, PPO
        scalars); None takes the env's parameters / the config's scalars."""
        cfg = self.config
        reward_index = jnp.asarray(reward_index, jnp.int32)
        if env_params is None:
            env_params = getattr(self.env, "params", None)
        if hyper is None:
            hyper = PPOHyper.from_config(cfg)
        key, k_policy, k_value, k_env = jax.random.split(key, 4)
        params = ppo_losses.PPONetworkParams(
            policy=_scale_last_layer(
                self.networks.policy_network.init(k_policy),
                cfg.policy_last_layer_scale,
            ),
            value=self.networks.value_network.init(k_value),
        )
        obs_spec = jax.ShapeDtypeStruct((self.env.observation_size,), jnp.float32)
        normalizer = running_statistics.init_state(obs_spec)
        env = self.train_wrapper(self._bind(self.env, reward_index, env_params))
        env_state = jax.vmap(env.reset)(jax.random.split(k_env, cfg.num_envs))
        zeros = jnp.zeros((cfg.num_envs,), jnp.float32)
        return RunState(
            params=params,
            opt_state=self.optimizer.init(params),
            normalizer=normalizer,
            value_stats=init_value_stats(),
            env_state=env_state,
            episode_return=zeros,
            episode_length=zeros,
            learning_rate=jnp.asarray(hyper.learning_rate, jnp.float32),
            key=key,
            iteration=jnp.zeros((), jnp.int32),
            reward_index=reward_index,
            env_params=env_params,
            hyper=hyper,
            average_policy=None if hyper.policy_average is None else params.policy,
        )

    @staticmethod
    def _bind(env: Any, reward_index: jax.Array, env_params: Any) -> Any:
        """``env`` with the run's formulation and parameters bound (traced)."""
        env = env.with_reward(reward_index)
        return env if env_params is None else env.with_params(env_params)

    def env_for(self, state: RunState) -> Any:
        """The unwrapped env of one run (its formulation and parameters)."""
        return self._bind(self.env, state.reward_index, state.env_params)

    @staticmethod
    def with_average_policy(state: RunState) -> RunState:
        """``state`` (one run or stacked) with its policy weights replaced by their
        moving average, so that everything that reads ``params.policy`` (evaluation,
        export, videos) uses the average.

        Raises:
            ValueError: the run kept no average (``policy_average`` None).
        """
        if state.average_policy is None:
            raise ValueError(
                "this run kept no average of its policy's weights: train it with "
                "--set policy_average=DECAY (e.g. 0.95), or score its last weights"
            )
        return state.replace(params=state.params.replace(policy=state.average_policy))

    def policy(self, state: RunState, deterministic: bool = True) -> Callable:
        """Policy ``(obs (..., obs_size), key) -> (action (..., 4), extras)``; the
        stochastic one with the std of ``state``'s iteration (`noise_scale_now`)."""
        # without a noise schedule Brax's own policy: the default program unchanged
        if deterministic or state.hyper.noise_final is None:
            return self._make_policy(
                (state.normalizer, state.params.policy), deterministic
            )
        dist = self.networks.parametric_action_distribution

        def sample(obs: jax.Array, key: jax.Array):
            logits = self.policy_logits(state, obs)
            raw = dist.sample_no_postprocessing(logits, key)
            return dist.postprocess(raw), self._policy_extras(logits, raw)

        return sample

    def noise_scale_now(self, state: RunState):
        """The factor on the policy's std at ``state.iteration`` (`noise_scale_at`;
        None: the network's std)."""
        return noise_scale_at(state.hyper, state.iteration, self.config.iterations)

    def policy_logits(
        self, state: RunState, obs: jax.Array, normalizer: Any = None, policy=None
    ) -> jax.Array:
        """The action distribution's parameters [..., 2A] on ``obs`` with the std of
        ``state``'s iteration, from ``state``'s normaliser and policy weights unless
        others are given."""
        logits = self.networks.policy_network.apply(
            state.normalizer if normalizer is None else normalizer,
            state.params.policy if policy is None else policy,
            obs,
        )
        noise = self.noise_scale_now(state)
        return logits if noise is None else scale_policy_noise(logits, noise)

    def _policy_extras(self, logits: jax.Array, raw: jax.Array) -> dict:
        """What the loss reads of an action drawn as ``raw`` (pre-tanh) from
        ``logits``: Brax's ``make_inference_fn`` extras."""
        dist = self.networks.parametric_action_distribution
        return {
            "log_prob": dist.log_prob(logits, raw),
            "raw_action": raw,
            "distribution_params": logits,
        }

    # -- env sharding (identity without env_axis) ----------------------------------
    def _pmean(self, tree: Any) -> Any:
        """Mean over devices of per-device means (equal env counts: the global mean)."""
        if self.env_axis is None:
            return tree
        return jax.lax.pmean(tree, self.env_axis)

    def _psum(self, tree: Any) -> Any:
        if self.env_axis is None:
            return tree
        return jax.lax.psum(tree, self.env_axis)

    def _own(self, x: jax.Array) -> jax.Array:
        """This device's rows of ``x`` [num_envs or env_shards, ...], computed whole
        on every device so that an env's randomness is independent of the split."""
        return x if self.env_axis is None else own_slice(x, self.env_axis)

    def _sample_actions(self, state: RunState, obs: jax.Array, key: jax.Array):
        """The stochastic policy on this device's ``obs`` [n, obs_size]: Brax's
        ``make_inference_fn`` policy, except that the noise is drawn for all
        ``num_envs`` and sliced (Brax's draws it for the local shape)."""
        if self.env_axis is None:
            return self.policy(state, deterministic=False)(obs, key)
        logits = self.policy_logits(state, obs)
        dist = self.networks.parametric_action_distribution
        raw = sharded_sample(dist.create_dist(logits), key, self.env_axis)
        return dist.postprocess(raw), self._policy_extras(logits, raw)

    # -- one iteration -----------------------------------------------------------------
    def _rollout(self, state: RunState, key: jax.Array):
        """Collect ``horizon`` steps from every env; returns data [T, N] and stats."""
        env = self.train_wrapper(self.env_for(state))
        # Lazy: the PPO layer imports no env package at module level (as run.py).
        from fars_jax.env.rewards import REWARD_PREFIX
        from fars_jax.env.wrappers import batched_step

        # One reset state per env per rollout (AutoReset.step_from); fold_in keeps the
        # rollout's own key stream.
        env_step = batched_step(
            env, jax.random.fold_in(key, 1), self.config.num_envs, select=self._own
        )

        def step(carry, k):
            env_state, ep_ret, ep_len = carry
            action, extras = self._sample_actions(state, env_state.obs, k)
            nxt = env_step(env_state, action)
            done = nxt.done
            ep_ret = ep_ret + nxt.reward
            ep_len = ep_len + 1.0
            metrics = nxt.metrics
            # Per-step means of reward terms; episode-end sums of everything else.
            # a tuple in the metrics' order, not a set: a set's order follows the
            # string hash seed, which would reorder the traced ops per process (a
            # different program, a compilation-cache miss)
            per_step = tuple(k_ for k_ in metrics if k_.startswith(REWARD_PREFIX))
            stats = {k_: jnp.mean(metrics[k_]) for k_ in per_step}
            ends = {
                k_: jnp.sum(done * v) for k_, v in metrics.items() if k_ not in per_step
            }
            ends["episode_return"] = jnp.sum(done * ep_ret)
            ends["episode_length"] = jnp.sum(done * ep_len)
            ends["episodes"] = jnp.sum(done)
            transition = types.Transition(
                observation=env_state.obs,
                action=action,
                reward=nxt.reward,
                discount=1.0 - done,
                next_observation=nxt.obs,
                extras={
                    "policy_extras": extras,
                    "state_extras": {"truncation": nxt.info["truncation"]},
                },
            )
            ep_ret = jnp.where(done > 0, 0.0, ep_ret)
            ep_len = jnp.where(done > 0, 0.0, ep_len)
            return (nxt, ep_ret, ep_len), (transition, stats, ends)

        keys = jax.random.split(key, self.config.horizon)
        carry = (state.env_state, state.episode_return, state.episode_length)
        (env_state, ep_ret, ep_len), (data, stats, ends) = jax.lax.scan(
            step, carry, keys
        )
        stats = self._pmean(jax.tree_util.tree_map(jnp.mean, stats))
        ends = self._psum(jax.tree_util.tree_map(jnp.sum, ends))
        return env_state, ep_ret, ep_len, data, stats, ends

    def _bootstrap_truncation(
        self, state: RunState, data, values: jax.Array | None = None
    ):
        """Fold the time-limit bootstrap into the reward; return data sans truncation.

        Brax's GAE masks the truncated transition out and bootstraps from the value of
        the state one step earlier, which leaves that state's value untrained (with a
        time feature in the observation it drifts and the critic can diverge). As
        rsl_rl and rl_games do, we instead add ``discount * V(s_t)`` to the reward of a
        truncated step (``s_t`` is the last observation the policy saw; the true final
        observation is lost to the auto-reset) and treat the step as terminal. The value
        uses the behaviour parameters and normaliser, so it is a constant target.
        ``values``: those values of ``data.observation`` [T, N] where the caller has
        them (None: computed here).
        """
        truncation = data.extras["state_extras"]["truncation"]
        if values is None:
            values = self._behaviour_values(state, data.observation)
        reward = data.reward + state.hyper.discount * truncation * values
        no_truncation = {"truncation": jnp.zeros_like(truncation)}
        extras = {**data.extras, "state_extras": no_truncation}
        return data._replace(reward=jax.lax.stop_gradient(reward), extras=extras)

    def _behaviour_values(self, state: RunState, obs: jax.Array) -> jax.Array:
        """The behaviour critic's values of ``obs`` [..., obs_size] in reward units
        (its output denormalised with ``value_normalization``)."""
        out = self.networks.value_network.apply(
            state.normalizer, state.params.value, obs
        )
        if not self.config.value_normalization:
            return out
        return denormalize_value(out, state.value_stats)

    def _update_value_stats(self, state: RunState, data, values: jax.Array) -> Any:
        """``state.value_stats`` after this iteration's behaviour ``values`` [T, N]
        and GAE returns on the folded rollout data [T, N] (rl_games'
        ``prepare_dataset``, before the epochs)."""
        hyper = state.hyper
        bootstrap = self._behaviour_values(state, data.next_observation[-1])
        truncation = data.extras["state_extras"]["truncation"]  # zeros once folded
        returns, _ = compute_gae(
            truncation,
            1 - data.discount,  # every ending is terminal once folded
            data.reward * hyper.reward_scaling,
            values,
            bootstrap,
            hyper.gae_lambda,
            hyper.discount,
        )
        return update_value_stats(state.value_stats, values, returns, self.env_axis)

    def _update_batch(self, state: RunState, data):
        """Rollout data [T, N] -> (the update's batch [N, T], the value statistics
        its loss uses): the time-limit bootstrap folded into the reward
        (``_bootstrap_truncation``), environments first."""
        # one pass of the critic over the batch serves the fold and the statistics
        values = self._behaviour_values(state, data.observation)
        data = self._bootstrap_truncation(state, data, values)
        value_stats = state.value_stats
        if self.config.value_normalization:
            value_stats = self._update_value_stats(state, data, values)
        batch = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)
        return batch, value_stats

    def _loss(
        self,
        params,
        normalizer,
        data,
        key,
        hyper: PPOHyper,
        value_stats=None,
        noise_scale=None,
    ):
        """The minibatch loss and metrics; ``value_stats`` is read only with
        ``value_normalization``, ``noise_scale`` (the behaviour policy's factor on
        its std, `noise_scale_now`) only with ``noise_final``."""
        cfg = self.config
        loss = ppo_loss if cfg.gae == "prefix_scan" else ppo_losses.compute_ppo_loss
        extra = {"value_stats": value_stats} if cfg.value_normalization else {}
        if noise_scale is not None:  # validated: prefix_scan's loss only
            extra["noise_scale"] = noise_scale
        return loss(
            params,
            normalizer,
            data,
            key,
            self.networks,
            entropy_cost=hyper.entropy_cost,
            discounting=hyper.discount,
            reward_scaling=hyper.reward_scaling,
            gae_lambda=hyper.gae_lambda,
            clipping_epsilon=hyper.clip_epsilon,
            normalize_advantage=True,
            vf_coefficient=hyper.value_loss_coef,
            **({} if self.env_axis is None else {"env_axis": self.env_axis}),
            **self._bounds,
            **extra,
        )

    def hyper_now(self, state: RunState) -> PPOHyper:
        """The run's PPO scalars as its next update uses them: the entropy bonus
        and the KL target of ``state.iteration`` (`entropy_cost_at`,
        `kl_target_at`)."""
        its = self.config.iterations
        return state.hyper.replace(
            entropy_cost=entropy_cost_at(state.hyper, state.iteration, its),
            kl_target=kl_target_at(state.hyper, state.iteration, its),
        )

    def _update(self, state: RunState, data, key: jax.Array):
        """``update_epochs`` passes of ``num_minibatches`` SGD steps on data [N, T]."""
        cfg = self.config
        grad_fn = jax.value_and_grad(self._loss, has_aux=True)
        hyper = self.hyper_now(state)
        noise = self.noise_scale_now(state)

        def sgd_step(carry, batch_and_key):
            params, opt_state, lr, stopped = carry
            batch, k = batch_and_key
            (_, metrics), grads = grad_fn(
                params, state.normalizer, batch, k, hyper, state.value_stats, noise
            )
            grads, metrics = self._pmean((grads, metrics))  # as Brax's pmap PPO
            # before the clip: how often max_grad_norm throttles the step, and
            # which network's gradient (one clip for both) sets the norm
            parts = optax.tree.norm(grads.policy), optax.tree.norm(grads.value)
            norm = jnp.hypot(*parts)  # the global norm the clip sees
            clipped = (norm > cfg.max_grad_norm).astype(jnp.float32)
            grad_stats = (norm, *parts, clipped)
            metrics = {**metrics, **dict(zip(GRAD_METRICS, grad_stats, strict=True))}
            updates, new_opt_state = self.optimizer.update(grads, opt_state, params)
            new_params = jax.tree_util.tree_map(
                lambda p, u: p - lr * u, params, updates
            )
            new_lr = adapt_learning_rate(lr, metrics["kl_mean"], hyper)
            if hyper.kl_stop is None:
                return (new_params, new_opt_state, new_lr, stopped), metrics
            stopped = stopped | (metrics["kl_mean"] > hyper.kl_stop)

            def keep(new, old):
                return jax.tree_util.tree_map(_select(stopped), old, new)

            metrics = {**metrics, "sgd_steps": 1.0 - stopped.astype(jnp.float32)}
            # The lr keeps adapting to every minibatch's KL, skipped or not: frozen with
            # the parameters it only ever saw KLs below the bar, so it could only grow
            # (from a stalled checkpoint it reached lr_max and the KL 1e7 in 20 its).
            carry = (
                keep(new_params, params),
                keep(new_opt_state, opt_state),
                new_lr,
                stopped,
            )
            return carry, metrics

        def epoch(carry, k):
            k_perm, k_sgd = jax.random.split(k)
            if cfg.env_shards == 1:
                perm = jax.random.permutation(k_perm, cfg.num_envs)
                batches = jax.tree_util.tree_map(
                    lambda x: x[perm].reshape(
                        (cfg.num_minibatches, cfg.minibatch_envs) + x.shape[1:]
                    ),
                    data,
                )
            else:
                batches = self._block_minibatches(k_perm, data)
            sgd_keys = jax.random.split(k_sgd, cfg.num_minibatches)
            return jax.lax.scan(sgd_step, carry, (batches, sgd_keys))

        stopped = jnp.zeros((), bool)
        carry = (state.params, state.opt_state, state.learning_rate, stopped)
        (params, opt_state, lr, _), metrics = jax.lax.scan(
            epoch, carry, jax.random.split(key, cfg.update_epochs)
        )
        return params, opt_state, lr, jax.tree_util.tree_map(jnp.mean, metrics)

    def _block_minibatches(self, key: jax.Array, data):
        """Data [n, T] (this device's envs) -> minibatches [M, n / M, T]: each of the
        config's ``env_shards`` equal blocks of envs is permuted with its own key
        (``split(key, env_shards)``) and minibatch m joins every block's m-th slice,
        blocks in order. A device holds whole blocks, so its part of minibatch m is
        the same envs in the same order as its columns of the unsharded one."""
        cfg = self.config
        num_local = jax.tree_util.tree_leaves(data)[0].shape[0]
        blocks = cfg.env_shards * num_local // cfg.num_envs  # blocks on this device
        block_envs = cfg.num_envs // cfg.env_shards
        keys = self._own(jax.random.split(key, cfg.env_shards))  # [blocks]
        perms = jax.vmap(lambda k: jax.random.permutation(k, block_envs))(keys)
        index = perms + block_envs * jnp.arange(blocks)[:, None]  # local env index
        index = index.reshape(blocks, cfg.num_minibatches, -1).swapaxes(0, 1)
        index = index.reshape(cfg.num_minibatches, -1)  # [M, blocks * M-th slice]
        return jax.tree_util.tree_map(lambda x: x[index], data)

    def _shift_sample(self, x: jax.Array, per_block: int) -> jax.Array:
        """The first ``per_block`` rows of each of this device's env blocks (the first
        ``per_block`` rows with one block), joined: x [n, ...] -> [blocks*per_block]."""
        if self.config.env_shards == 1:
            return x[:per_block]
        blocks = self.config.env_shards * x.shape[0] // self.config.num_envs
        x = x.reshape((blocks, -1) + x.shape[1:])[:, :per_block]
        return x.reshape((-1,) + x.shape[2:])

    def _policy_shift(self, state: RunState, data, params, normalizer):
        """How far this iteration moved the behaviour policy, on the first
        ``minibatch_envs`` envs of the batch data [N, T]: KL (as ``kl``) to (a) the same
        parameters under the updated normaliser, ``kl_normalizer``; (b) the next
        behaviour policy (new parameters and normaliser), ``kl_iteration``; and, on
        ``FEATURE_KL_SAMPLES`` of those observations, (c) the largest KL that updating
        one observation feature's statistics alone causes, ``kl_normalizer_feature_kl``,
        with that feature's index, ``kl_normalizer_feature`` (-1 without
        normalisation). The adaptive lr sees only the parameters' share of (b); (a) is
        the share it cannot see, (c) says which input carries it.

        With ``env_shards`` B > 1 "the first envs" are the first ``minibatch_envs /
        B`` of every block and the sample is ``FEATURE_KL_SAMPLES / B`` of each
        block's observations, so that the envs sharded (whole blocks a device) give
        the same figures."""
        cfg = self.config
        per_block = cfg.minibatch_envs // cfg.env_shards
        sub = self._shift_sample(data.observation, per_block)
        old = data.extras["policy_extras"]["distribution_params"]
        old = self._shift_sample(old, per_block)

        def apply(norm, policy, obs):  # with the behaviour policy's factor on its std
            return self.policy_logits(state, obs, norm, policy)

        out = {
            "kl_iteration": policy_kl(
                self.networks, apply(normalizer, params.policy, sub), old
            )
        }
        if not self.config.normalize_observations:
            # Without normalisation the behaviour logits are that policy already.
            out["kl_normalizer"] = policy_kl(self.networks, old, old)
            out["kl_normalizer_feature"] = jnp.asarray(-1.0, jnp.float32)
            out["kl_normalizer_feature_kl"] = out["kl_normalizer"]
            return self._pmean(out)
        out["kl_normalizer"] = policy_kl(
            self.networks, apply(normalizer, state.params.policy, sub), old
        )
        out = self._pmean(out)
        # Feature j's attribution: the old statistics with row j's mean and std
        # replaced by the updated ones; one vmapped forward pass over all F features.
        blocks = cfg.env_shards * data.observation.shape[0] // cfg.num_envs
        samples = max(1, FEATURE_KL_SAMPLES // cfg.env_shards)  # per block

        def few(x):  # [blocks * per_block, T, C] -> [blocks * samples, C]
            x = x.reshape(blocks, -1, x.shape[-1])
            stride = max(1, x.shape[1] // samples)
            return x[:, ::stride][:, :samples].reshape(-1, x.shape[-1])

        few_obs, few_old = few(sub), few(old)
        size = state.normalizer.mean.shape[-1]
        one_hot = jnp.eye(size, dtype=bool)  # [F, F]

        def kl_of_feature(mask):
            mixed = state.normalizer.replace(
                mean=jnp.where(mask, normalizer.mean, state.normalizer.mean),
                std=jnp.where(mask, normalizer.std, state.normalizer.std),
            )
            logits = apply(mixed, state.params.policy, few_obs)
            return policy_kl(self.networks, logits, few_old)

        per_feature = self._pmean(jax.vmap(kl_of_feature)(one_hot))  # [F]
        out["kl_normalizer_feature"] = jnp.argmax(per_feature).astype(jnp.float32)
        out["kl_normalizer_feature_kl"] = jnp.max(per_feature)
        return out

    def iteration(self, state: RunState) -> tuple[RunState, dict[str, jax.Array]]:
        """One PPO iteration: rollout, normaliser update, SGD; scalar metrics."""
        key, k_roll, k_update = jax.random.split(state.key, 3)
        env_state, ep_ret, ep_len, data, stats, ends = self._rollout(state, k_roll)
        data, value_stats = self._update_batch(state, data)
        state = state.replace(value_stats=value_stats)  # what the loss reads
        params, opt_state, lr, losses = self._update(state, data, k_update)
        # The normaliser moves after the SGD, so the loss sees the observations as the
        # behaviour policy saw them (else the first iterations' KL is pure rescaling).
        normalizer = state.normalizer
        if self.config.normalize_observations:
            normalizer = running_statistics.update(
                normalizer, data.observation, pmap_axis_name=self.env_axis
            )
            if self.config.obs_norm_iterations is not None:
                frozen = state.iteration >= self.config.obs_norm_iterations
                keep = functools.partial(jax.tree_util.tree_map, _select(frozen))
                normalizer = normalizer.replace(
                    count=keep(state.normalizer.count, normalizer.count),
                    mean=keep(state.normalizer.mean, normalizer.mean),
                    summed_variance=keep(
                        state.normalizer.summed_variance, normalizer.summed_variance
                    ),
                    std=keep(state.normalizer.std, normalizer.std),
                )
        shift = self._policy_shift(state, data, params, normalizer)
        loc = data.extras["policy_extras"]["distribution_params"]
        loc = loc[..., : self.env.action_size]

        episodes = ends.pop("episodes")
        denom = jnp.maximum(episodes, 1.0)
        # Means over episodes that ended this iteration (NaN-free when none ended).
        episode_means = {
            k: jnp.where(episodes > 0, v / denom, jnp.nan) for k, v in ends.items()
        }
        metrics = {
            **stats,
            **episode_means,
            "episodes": episodes,
            "loss/policy": losses["policy_loss"],
            "loss/value": losses["v_loss"],
            "loss/entropy": losses["entropy_loss"],
            "loss/total": losses["total_loss"],
            "kl": losses["kl_mean"],
            **shift,
            **{k: losses[k] for k in GRAD_METRICS},
            "policy_std": losses["policy_dist_mean_std"],
            "policy_mean_abs": self._pmean(jnp.mean(jnp.abs(loc))),
            "learning_rate": lr,
        }
        if "sgd_steps" in losses:  # kl_stop: the fraction of SGD steps taken
            metrics["sgd_steps"] = losses["sgd_steps"]
        if self.config.value_normalization:
            stats = (value_stats.mean, value_stats.std)
            metrics.update(dict(zip(VALUE_METRICS, stats, strict=True)))
        finite = _tree_all_finite(params) & jnp.isfinite(losses["total_loss"])
        metrics["finite"] = finite.astype(jnp.float32)
        average = state.average_policy
        if average is not None:  # Polyak: a = d a + (1 - d) p, after the update
            decay = state.hyper.policy_average
            average = jax.tree.map(
                lambda a, p: decay * a + (1.0 - decay) * p, average, params.policy
            )
        new_state = state.replace(
            average_policy=average,
            params=params,
            normalizer=normalizer,
            opt_state=opt_state,
            learning_rate=lr,
            env_state=env_state,
            episode_return=ep_ret,
            episode_length=ep_len,
            key=key,
            iteration=state.iteration + 1,
        )
        return new_state, metrics

    def chunk(self, state: RunState, num_iterations: int):
        """``num_iterations`` iterations as one ``lax.scan``; metrics stacked (K,)."""
        return jax.lax.scan(
            lambda s, _: self.iteration(s), state, None, length=num_iterations
        )

    # -- many runs as one program ------------------------------------------------
    @functools.cached_property
    def init_runs(self) -> Callable[..., RunState]:
        """jit(vmap(init)): keys (R, 2), reward indices (R,), stacked env parameters
        and PPO scalars (leading R axis, or None for the defaults) -> RunState."""
        return jax.jit(jax.vmap(self.init))

    @functools.cached_property
    def run_chunk(self) -> Callable[..., tuple[RunState, dict[str, jax.Array]]]:
        """jit(vmap(chunk)) over runs; ``num_iterations`` is static."""
        return jax.jit(jax.vmap(self.chunk, in_axes=(0, None)), static_argnums=1)


def make_train(
    config: PPOConfig, env: Any, train_wrapper: Callable[[Any], Any] | None = None
) -> Callable:
    """The whole training as one pure function: ``train(key, reward_index,
    env_params=None, hyper=None)`` (None: the env's parameters, the config's scalars).

    Returns ``(final RunState, metrics)`` with metrics stacked over iterations. It can
    be jitted and vmapped: ``jax.jit(jax.vmap(make_train(cfg, env, AutoReset)))(keys,
    rewards)`` trains a sweep as one program. For the racing env pass
    ``train_wrapper=fars_jax.env.AutoReset`` (episodes must restart on new tracks). The
    CLI instead runs ``Trainer.run_chunk`` piecewise to log and checkpoint between
    chunks; both give identical results.
    """
    trainer = Trainer(config, env, train_wrapper)

    def train(
        key: jax.Array,
        reward_index: jax.Array | int = 0,
        env_params: Any = None,
        hyper: PPOHyper | None = None,
    ):
        state = trainer.init(key, reward_index, env_params, hyper)
        return trainer.chunk(state, config.iterations)

    return train
