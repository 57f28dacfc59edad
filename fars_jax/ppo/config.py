"""PPO configuration: a frozen dataclass, named presets, validation up front."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from typing import Any

from flax import struct

from fars_jax.options import check_choices

ACTIVATIONS = ("elu", "relu", "swish", "tanh")
GAE_METHODS = ("prefix_scan", "brax_scan")
POLICY_DISTRIBUTIONS = ("tanh_normal", "normal")
"""How the policy's actions are distributed (`PPOConfig.policy_distribution`):
"tanh_normal" Brax's (a Gaussian whose mean and softplus scale are MLP outputs, squashed
by tanh), "normal" rl_games' ``continuous_a2c_logstd`` with ``fixed_sigma`` (a Gaussian
whose mean is the MLP output and whose log std is a parameter of its own, the same in
every state; actions clipped to [-1, 1] by the env, plus rl_games' bounds loss)."""
PPO_CHOICES: dict[str, tuple[str, ...]] = {
    "gae": GAE_METHODS,
    "activation": ACTIVATIONS,
    "policy_distribution": POLICY_DISTRIBUTIONS,
}
"""The string fields of `PPOConfig` and their choices."""
HYPER_FIELDS: tuple[str, ...] = (
    "learning_rate",
    "lr_min",
    "lr_max",
    "kl_target",
    "kl_stop",
    "kl_final",
    "clip_epsilon",
    "entropy_cost",
    "entropy_final",
    "noise_final",
    "discount",
    "gae_lambda",
    "value_loss_coef",
    "reward_scaling",
    "policy_average",
)
"""The `PPOConfig` scalars the update reads as traced values (`PPOHyper`): runs
that differ only in these vmap into one program (``fars-train --sweep``)."""


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of one PPO run (all runs of a sweep share them).

    Shape fields (``num_envs``, ``horizon``, ``num_minibatches``...) are static:
    changing them recompiles. Derived sizes are properties and never stored.
    """

    num_envs: int = 2048
    """Parallel environments per run."""
    horizon: int = 128
    """Environment steps per environment per iteration (rollout length)."""
    iterations: int = 400
    """PPO iterations ("epochs" in the paper and in rl_games)."""
    update_epochs: int = 5
    """Passes over each rollout batch ("mini-epochs" in rl_games)."""
    num_minibatches: int = 4
    """Minibatches per pass; each holds ``num_envs // num_minibatches`` whole
    environment trajectories (Brax's layout: GAE is recomputed per minibatch with the
    current critic)."""
    env_shards: int = 1
    """Equal blocks of environments that each SGD epoch permutes separately: minibatch
    m joins every block's m-th slice. 1 is one permutation of all envs; ``fars-train
    --shard envs --devices D`` sets D (each device owns whole blocks, so it builds its
    part of every minibatch without communication), and the same value on one device
    trains the same minibatches (docs/ppo.md). num_envs / num_minibatches must divide
    by it."""
    learning_rate: float = 4e-4
    """Initial Adam learning rate."""
    kl_target: float | None = 0.008
    """rl_games' adaptive schedule: after each minibatch, lr /= 1.5 if KL > 2 target,
    lr *= 1.5 if KL < target / 2, clamped to [lr_min, lr_max]. None keeps lr fixed."""
    lr_min: float = 1e-6
    lr_max: float = 1e-2
    kl_stop: float | None = None
    """Early stopping (Spinning Up's PPO stops at 1.5 x its target KL): once a
    minibatch's KL to the behaviour policy, measured before its step, exceeds this, the
    iteration's remaining SGD steps are skipped (the KL-adaptive lr still sees every
    minibatch's KL). None: every step is taken."""
    kl_final: float | None = None
    """The adaptive schedule's KL target falls linearly from ``kl_target`` at the
    first iteration to this at the last (``iterations``; the same line as
    ``entropy_final``), so the policy's steps shrink over the run and its last
    iterations settle what it learned; None keeps the target constant (rl_games').
    Needs ``kl_target``."""
    clip_epsilon: float = 0.2
    entropy_cost: float = 0.01
    entropy_final: float | None = None
    """The entropy bonus falls linearly from ``entropy_cost`` at the first iteration
    to this at the last (``iterations``: a longer run stretches the schedule); None
    keeps it constant (Brax's). A constant bonus holds the policy's noise where it
    starts, none at all slows the early learning (docs/ppo.md): this keeps the early
    exploration and lets the noise fall late."""
    noise_final: float | None = None
    """The policy's noise multiplied by a factor that falls linearly from 1 at the
    first iteration to this at the last (the same line as ``entropy_final``): the
    pre-tanh std of the actions the rollouts draw, and that the loss's ratios,
    entropy and KL see, is this factor times the network's, so the training noise
    falls towards the mode that is flown while the network still learns its own
    scale. None: the network's std as it is (Brax's). "tanh_normal" and the
    ``prefix_scan`` loss only."""
    policy_average: float | None = 0.95
    """Keep an exponential moving average of the policy's weights (Polyak
    averaging), updated after every iteration with this decay: 0.95 weighs the last
    ~20 iterations. It does not change training (the rollouts and updates use the
    current weights); it is the policy fars-eval, fars-export and the videos fly by
    default (``--weights last``: the last iterate), with the run's last observation
    statistics (the evidence for the default: docs/ppo.md). None: no average is kept
    (the run state has none, the last weights are the policy)."""
    discount: float = 0.995
    """Per control step: 0.995 looks 2 s ahead at 100 Hz (IsaacLab's quadcopter: 0.99
    at 50 Hz), long enough to see the gate after next; at 0.99 (1 s) Hard's policies
    lost their laps on the short legs (docs/ppo.md)."""
    gae_lambda: float = 0.95
    value_loss_coef: float = 1.0
    """Weight of the value loss; Brax's loss is ``0.5 * coef * MSE``."""
    max_grad_norm: float = 1.0
    reward_scaling: float = 1.0
    normalize_observations: bool = True
    value_normalization: bool = False
    """rl_games' ``normalize_value`` (IsaacLab's quadcopter sets it): the critic
    predicts values in units of a running mean and std of its targets
    (`fars_jax.ppo.value_norm`), so the value loss and its share of the one
    gradient clip do not grow with the returns. False: Brax's raw values. Static."""
    obs_norm_clip: float | None = 10.0
    """Normalised observations are clipped to +-this (None: no clip). Without it, a
    feature constant so far (running std at its 1e-6 floor) enters the networks as
    ~1e6 the first time it changes: the racing env's phase flag does at the first lap,
    and on the H200 sweep the KL first passed 1e3 (up to 1e14) in that iteration in
    11 of the 14 runs that lapped (docs/RESULTS_ARCHIVE_2026-12-13.md)."""
    obs_norm_iterations: int | None = None
    """The normaliser's statistics are updated in the first this-many iterations only,
    then fixed (rsl_rl's ``until``; None: always updated). On the H200 sweep the
    policies that collapsed with the lr at its floor were moved mostly by the
    normaliser's updates (``kl_normalizer``, docs/RESULTS_ARCHIVE_2026-12-13.md):
    this is the switch that
    tests whether fixing the statistics prevents it."""
    gae: str = "prefix_scan"
    """How the loss computes GAE (same values): "prefix_scan" (``fars_jax.ppo.gae``,
    log2(horizon) whole-array steps) or "brax_scan" (Brax's ``compute_ppo_loss`` as
    is, a horizon-trip ``lax.scan``; kept as the reference the benchmark times)."""
    policy_hidden: tuple[int, ...] = (128, 128)
    value_hidden: tuple[int, ...] = (128, 128)
    activation: str = "elu"
    policy_last_layer_scale: float = 0.01
    """The policy's output layer starts scaled by this (Andrychowicz et al. 2021,
    "What matters in on-policy RL"): the initial mean action is ~0, which the racing
    env maps to hover thrust, instead of a random motor differential that flips the
    drone within half a second."""
    action_std_scale: float = 1.0
    """Multiplies the policy's Gaussian std (Brax's ``var_scale``): the initial
    pre-tanh std is ``0.69 * action_std_scale`` ("tanh_normal" only)."""
    policy_distribution: str = "tanh_normal"
    """`POLICY_DISTRIBUTIONS`. Static: the two have different parameters (a folder
    keeps the one it was trained with; folders from before this field are
    "tanh_normal")."""
    init_action_std: float = 1.0
    """"normal" only: the std every action dimension starts with (rl_games'
    ``sigma_init`` 0 is a log std of 0, std 1)."""
    bounds_loss_coef: float = 1e-4
    """"normal" only: weight of rl_games' bounds loss, the mean over samples of
    ``sum_a relu(mu_a - 1.1)^2 + relu(-1.1 - mu_a)^2`` on the Gaussian mean (rl_games'
    IsaacGymEnvs / IsaacLab configs: 0.0001); keeps the mean inside the action range
    the env clips to."""
    chunk_iterations: int = 10
    """Iterations per jitted ``lax.scan`` chunk: the host logs, shows progress and may
    checkpoint between chunks without retracing."""
    checkpoint_every: int = 50
    """Checkpoint every K iterations (rounded up to whole chunks) and at the end."""

    def __post_init__(self) -> None:
        self.validate()

    # -- derived sizes -----------------------------------------------------------------
    @property
    def batch_size(self) -> int:
        """Transitions collected per run per iteration."""
        return self.num_envs * self.horizon

    @property
    def minibatch_envs(self) -> int:
        """Environment trajectories per minibatch."""
        return self.num_envs // self.num_minibatches

    @property
    def env_steps_per_iteration(self) -> int:
        return self.batch_size

    @property
    def total_env_steps(self) -> int:
        return self.batch_size * self.iterations

    # -- checks ------------------------------------------------------------------------
    def validate(self) -> None:
        """Raise ValueError on settings that cannot train, before anything compiles."""
        positive = (
            "num_envs",
            "horizon",
            "iterations",
            "update_epochs",
            "num_minibatches",
            "chunk_iterations",
            "checkpoint_every",
        )
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.num_envs % self.num_minibatches:
            raise ValueError(
                f"num_envs={self.num_envs} does not split into "
                f"num_minibatches={self.num_minibatches}: choose num_envs divisible by "
                f"{self.num_minibatches} (minibatches hold whole env trajectories)"
            )
        if not isinstance(self.env_shards, int) or self.env_shards < 1:
            raise ValueError(
                f"env_shards must be a positive integer, got {self.env_shards!r}"
            )
        if self.minibatch_envs % self.env_shards:
            raise ValueError(
                f"num_envs={self.num_envs} / num_minibatches={self.num_minibatches} = "
                f"{self.minibatch_envs} envs a minibatch do not split into "
                f"env_shards={self.env_shards} blocks: choose num_envs divisible by "
                f"{self.num_minibatches * self.env_shards}"
            )
        for name in (
            "learning_rate",
            "lr_min",
            "lr_max",
            "max_grad_norm",
            "action_std_scale",
            "init_action_std",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not self.lr_min <= self.learning_rate <= self.lr_max:
            raise ValueError(
                f"learning_rate={self.learning_rate} must lie in "
                f"[lr_min={self.lr_min}, lr_max={self.lr_max}]"
            )
        if self.obs_norm_clip is not None and not self.obs_norm_clip > 0:
            raise ValueError(
                f"obs_norm_clip must be > 0 or None, got {self.obs_norm_clip!r}"
            )
        until = self.obs_norm_iterations
        if until is not None and (not isinstance(until, int) or until < 0):
            raise ValueError(
                f"obs_norm_iterations must be an integer >= 0 or None, got {until!r}"
            )
        for name in ("kl_target", "kl_stop", "kl_final", "noise_final"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be > 0 or None, got {value!r}")
        if self.kl_final is not None and self.kl_target is None:
            raise ValueError(
                "kl_final is where the adaptive lr's KL target ends, and kl_target is "
                "none (a fixed lr): set kl_target too, or kl_final=none"
            )
        if self.noise_final is not None and self.policy_distribution != "tanh_normal":
            raise ValueError(
                "noise_final scales the tanh-normal policy's std, and "
                "policy_distribution=normal learns its std as a parameter of its own: "
                "use policy_distribution=tanh_normal or noise_final=none"
            )
        if self.noise_final is not None and self.gae == "brax_scan":
            raise ValueError(
                "gae=brax_scan is Brax's loss as is, with the network's own std: "
                "noise_final needs gae=prefix_scan"
            )
        for name in ("entropy_cost", "entropy_final"):
            value = getattr(self, name)
            if value is not None and not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        if self.policy_average is not None and not 0.0 <= self.policy_average < 1.0:
            raise ValueError(
                f"policy_average must be in [0, 1) or None, got {self.policy_average!r}"
            )
        for name in ("discount", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 < self.clip_epsilon < 1.0:
            raise ValueError(f"clip_epsilon must be in (0, 1), got {self.clip_epsilon}")
        if not self.bounds_loss_coef >= 0:
            raise ValueError(
                f"bounds_loss_coef must be >= 0, got {self.bounds_loss_coef!r}"
            )
        check_choices(self, PPO_CHOICES)
        if (
            self.policy_distribution == "normal"
            and self.bounds_loss_coef > 0
            and self.gae == "brax_scan"
        ):
            raise ValueError(
                "gae=brax_scan is Brax's loss as is, without the bounds loss of "
                "policy_distribution=normal: use gae=prefix_scan or "
                "bounds_loss_coef=0"
            )
        if self.value_normalization and self.gae == "brax_scan":
            raise ValueError(
                "gae=brax_scan is Brax's loss as is, with raw values: "
                "value_normalization=true needs gae=prefix_scan"
            )
        if not self.policy_hidden or not self.value_hidden:
            raise ValueError("policy_hidden and value_hidden need at least one layer")

    # -- (de)serialisation -------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(self).items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PPOConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - fields)
        if unknown:
            raise ValueError(f"unknown PPOConfig fields: {', '.join(unknown)}")
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        # Folders written before obs_norm_clip existed trained without a clip: keep
        # their policies' inputs as they were (evaluation, --resume).
        kwargs.setdefault("obs_norm_clip", None)
        # ... and those from before policy_average kept no average of the weights
        kwargs.setdefault("policy_average", None)
        return cls(**kwargs)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


@struct.dataclass
class PPOHyper:
    """One run's traced PPO scalars (`HYPER_FIELDS`; their meaning: `PPOConfig`).

    ``kl_target`` / ``kl_stop`` / ``kl_final`` / ``entropy_final`` /
    ``noise_final`` / ``policy_average`` are None (a static "off") where the
    config's are.
    """

    learning_rate: Any
    lr_min: Any
    lr_max: Any
    kl_target: Any
    kl_stop: Any
    kl_final: Any
    clip_epsilon: Any
    entropy_cost: Any
    entropy_final: Any
    noise_final: Any
    discount: Any
    gae_lambda: Any
    value_loss_coef: Any
    reward_scaling: Any
    policy_average: Any

    @classmethod
    def from_config(cls, config: PPOConfig, **overrides: float) -> PPOHyper:
        """The config's scalars as float32 arrays, with ``overrides`` applied.

        Raises:
            ValueError: an override of a field that is not in HYPER_FIELDS, or of
            one the config switches off (None: ``kl_target``, ``kl_stop``,
            ``kl_final``, ``entropy_final``, ``noise_final``, ``policy_average``).
        """
        import jax.numpy as jnp

        values = {f: getattr(config, f) for f in HYPER_FIELDS}
        for name, value in overrides.items():
            if name not in HYPER_FIELDS:
                raise ValueError(
                    f"{name!r} is not a traced PPO scalar; valid: "
                    f"{', '.join(HYPER_FIELDS)}"
                )
            if values[name] is None:
                raise ValueError(
                    f"{name} is off (none) in this config; set it with --set "
                    f"{name}=VALUE first to sweep it"
                )
            values[name] = value
        checked = dataclasses.replace(
            config, **{k: v for k, v in values.items() if k in overrides}
        )  # validates the swept values as a config would
        del checked
        return cls(
            **{
                k: None if v is None else jnp.asarray(v, jnp.float32)
                for k, v in values.items()
            }
        )


PRESETS: dict[str, PPOConfig] = {
    # The paper's settings (rl_games on IsaacLab): 2048 envs x 128 steps x 400 epochs.
    "paper": PPOConfig(),
    # Sized for a 2-core CPU machine: finishes in minutes and visibly learns on Easy
    # (256 envs rather than 128: more gates per deterministic episode for about twice
    # the training time; measured in docs/RESULTS.md). The discount stays 0.99: at
    # this size the quick start's mode crashed in every episode with 0.995
    # (docs/ppo.md).
    "cpu": PPOConfig(
        num_envs=256,
        horizon=64,
        iterations=150,
        update_epochs=4,
        num_minibatches=4,
        chunk_iterations=10,
        checkpoint_every=50,
        discount=0.99,
        # at 150 iterations the runs still climb and an average over the last ~20
        # lags them: the quick start's three seeds passed fewer gates with it
        # (docs/ppo.md)
        policy_average=None,
    ),
}


def _parse_value(name: str, kind: str, text: str) -> Any:
    """``text`` as the type annotated ``kind`` of field ``name``."""
    low = text.strip().lower()
    if kind.endswith("| None") and low in ("none", "null"):
        return None
    base = kind.removesuffix(" | None")
    try:
        if base == "bool":
            if low not in ("true", "false", "1", "0"):
                raise ValueError
            return low in ("true", "1")
        if base == "int":
            return int(text)
        if base == "float":
            return float(text)
        if base == "tuple[int, ...]":
            return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        hint = {"bool": "true or false", "tuple[int, ...]": "e.g. 128,128"}
        none = " or none" if kind.endswith("| None") else ""
        raise ValueError(
            f"{name}={text!r}: expected {hint.get(base, base)}{none}"
        ) from None
    return text


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["field=value", ...]`` (the CLI's ``--set``) -> typed PPOConfig overrides.

    Raises:
        ValueError: an item without ``=``, an unknown field (the message lists the
        valid ones) or a value that does not parse as the field's type.
    """
    kinds = {f.name: str(f.type) for f in dataclasses.fields(PPOConfig)}
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise ValueError(f"--set {item!r}: expected FIELD=VALUE")
        if name not in kinds:
            raise ValueError(
                f"unknown PPOConfig field {name!r}; valid: {', '.join(kinds)}"
            )
        out[name] = _parse_value(name, kinds[name], text)
    return out


def preset(name: str, **overrides: Any) -> PPOConfig:
    """Return the named preset with ``overrides`` applied (validated)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides)
