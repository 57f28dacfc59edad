"""The drone-racing environment on MJX (Brax `Env` API). See docs/env.md."""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import base as brax_base
from mujoco import mjx

from fars_jax.env import collision, quadrotor
from fars_jax.env.params import ENV_SCALARS, EnvParams, as_arrays
from fars_jax.env.rewards import (
    REWARD_PREFIX,
    REWARD_TERMS,
    REWARDS,
    VD_MODES,
    RewardWeights,
    StepGeometry,
    reward_index,
    reward_terms,
    vd_value,
)
from fars_jax.env.scenarios import ARENA_HIGH, ARENA_LOW, Scenario, get_scenario
from fars_jax.env.track import Track, sample_track
from fars_jax.fuzzy.reward import RULE_TABLES, vd_system
from fars_jax.options import check_choices

RACING, HOVER = 0, 1
"""Values of info["phase"]."""

EVENT_KEYS: tuple[str, ...] = (
    "gates_passed",
    "collision",
    "miss",
    "out_of_bounds",
    "nonfinite",
    "nonfinite_action",
    "success",
)
"""Per-episode metrics of `step` (the trainer averages them over episodes that end)."""
METRIC_KEYS: tuple[str, ...] = (
    tuple(REWARD_PREFIX + k for k in REWARD_TERMS) + EVENT_KEYS
)
"""Every key of ``state.metrics``: the reward terms (`REWARD_TERMS`), then events."""

OBS_LAYOUT: tuple[tuple[str, int], ...] = (
    (
        "target_pos_body",
        3,
    ),  # active gate (goal when hovering) - p, body frame / pos_scale
    ("target_normal_body", 3),  # its normal, body frame
    ("next_pos_body", 3),  # next gate (goal after the last gate) - p, body / pos_scale
    ("next_normal_body", 3),  # its normal, body frame
    ("vel_body", 3),  # linear velocity, body frame / vel_scale
    ("rotation", 9),  # body-to-world rotation matrix, row-major
    ("angvel_body", 3),  # body rates / angvel_scale
    ("prev_action", 4),  # last applied action in [-1, 1]
    ("phase", 1),  # 0 racing, 1 hovering at the goal
    ("height", 1),  # z / pos_scale
)
"""Observation vector, in order (name, size): 33 floats."""


def observation_feature_names() -> tuple[str, ...]:
    """One name per observation float, ``name[i]`` for a block of several (e.g.
    ``vel_body[2]``), plain ``name`` for a single one: decodes a feature index such as
    the trainer's ``kl_normalizer_feature`` metric."""
    return tuple(
        name if size == 1 else f"{name}[{i}]"
        for name, size in OBS_LAYOUT
        for i in range(size)
    )


VD_SPEEDS = ("speed", "closing")
"""The fuzzy r_vd's speed input (`EnvConfig.vd_speed`)."""


def vd_speed_input(mode: str, v: jax.Array, p: jax.Array, target: jax.Array):
    """Speed fed to r_vd: |v| ("speed") or max(0, v . (target - p) / |target - p|)
    ("closing"); v, p, target (..., 3) world frame -> (...)."""
    if mode == "speed":
        return jnp.linalg.norm(v, axis=-1)
    to_target = target - p
    dist = jnp.maximum(jnp.linalg.norm(to_target, axis=-1), 1e-6)
    return jnp.maximum(jnp.sum(v * to_target, axis=-1) / dist, 0.0)


CONTACT_MODELS = ("mjx", "analytic")
"""How contacts are found: MJX's collision pipeline, or `fars_jax.env.collision`'s
closed-form capsule test with MJX's contacts off (same episodes end, much cheaper)."""

PHYSICS_MODELS = ("lean", "full")
"""What MJX integrates under ``contacts="analytic"``: the drone alone
(`quadrotor.build_drone_model`) or the whole model with MJX's contacts off."""

ENV_CHOICES: dict[str, tuple[str, ...]] = {
    "vd_mode": VD_MODES,
    "vd_speed": VD_SPEEDS,
    "action_mapping": quadrotor.ACTION_MAPPINGS,
    "contacts": CONTACT_MODELS,
    "physics_model": PHYSICS_MODELS,
    "rules": tuple(RULE_TABLES),
}
"""The string fields of `EnvConfig` and their choices."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Everything `make(scenario, reward, **overrides)` can override.

    Attributes:
        episode_seconds: time limit (truncation), s.
        action_mapping: "hover" (a = 0 is hover thrust) or "affine" (a = 0 is half
            thrust); both map [-1, 1] monotonically onto [0, thrust_max].
        start_pos_noise: uniform perturbation of the start position per axis, m.
        start_yaw_noise_deg: uniform perturbation of the start yaw, deg.
        start_tilt_noise_deg: uniform roll and pitch at the start, deg.
        start_vel_noise: uniform start velocity per axis, m/s.
        start_angvel_noise: uniform start body rates per axis, rad/s.
        pass_margin: the drone's centre must cross the gate plane at least this far
            inside the opening's edge to count as a pass, m.
        miss_ends_episode: 1.0: crossing the active gate's plane outside the opening
            ends the episode and pays `die`; 0.0: the episode goes on (the paper
            ends episodes on collision only).
        entry_offset: on the exit side of the active gate the approach distance (the
            shaping potential and the fuzzy distance input) runs through the entry
            point g - entry_offset * n, m (0: straight to the centre).
        pos_scale, vel_scale, angvel_scale: observation scales (m, m/s, rad/s).
        obs_clip: observations are clipped to [-obs_clip, obs_clip].
        vd_mode: a shortcut for how the fuzzy formulations pay r_vd: "per_step"
            (weights as given) or "potential" (`vd` moves to `vd_potential`);
            `RewardWeights` has the three ways (per step, potential, progress).
        vd_speed: the fuzzy system's speed input: "speed" (default, the paper's
            |v|) or "closing" (the velocity component towards the active target,
            0 when moving away); docs/rewards.md.
        contacts: "analytic" (default: MJX's contacts off; `fars_jax.env.collision`
            tests the same capsules in closed form on the same pre-step state, the
            same episodes end; 3.5x the env step on an H100, docs/PERFORMANCE.md)
            or "mjx" (MJX's collision pipeline finds contacts: the default before
            2026-12-23 night, kept to compare).
        physics_model: what MJX steps under ``contacts="analytic"``: "lean"
            (default) the drone alone, no gates and no geoms (the same dynamics; 2
            bodies instead of 10, none of the 42 geoms), "full" the whole model with
            MJX's contacts off (the path before 2026-12-23, kept to compare). MJX's
            contacts need the gates: under ``contacts="mjx"`` it steps the whole
            model either way.
        decimation: physics steps per control step (IsaacLab's name): the policy
            acts every ``decimation * timestep`` s and its action is held for that
            many mjx.steps; 1 = 100 Hz control (default), 2 = 50 Hz (IsaacLab's
            quadcopter). A contact on any of the physics steps ends the episode.
        rules: the rule table of both fuzzy r_vd systems (a name of
            `fars_jax.fuzzy.RULE_TABLES`): "monotone" (default: nearer is never
            worse at equal speed, the paper's text; docs/rewards.md) or "paper"
            (the paper's table). A ``fuzzy_systems`` argument of `params` (a user's
            spec) keeps its own rules.
        drone: physical parameters.
        weights: reward coefficients.
    """

    episode_seconds: float = 15.0
    action_mapping: str = "hover"
    start_pos_noise: float = 0.1
    start_yaw_noise_deg: float = 5.0
    start_tilt_noise_deg: float = 3.0
    start_vel_noise: float = 0.1
    start_angvel_noise: float = 0.1
    pass_margin: float = 0.02
    miss_ends_episode: float = 0.0
    entry_offset: float = 1.0
    pos_scale: float = 2.0
    vel_scale: float = 5.0
    angvel_scale: float = 10.0
    obs_clip: float = 10.0
    vd_mode: str = "per_step"
    vd_speed: str = "speed"
    contacts: str = "analytic"
    physics_model: str = "lean"
    decimation: int = 1
    rules: str = "monotone"
    drone: quadrotor.DroneParams = quadrotor.DroneParams()
    weights: RewardWeights = RewardWeights()

    def __post_init__(self):
        check_choices(self, ENV_CHOICES)
        for f in dataclasses.fields(self):
            if isinstance(f.default, float) and not _is_number(getattr(self, f.name)):
                raise ValueError(
                    f"{f.name} must be a number, got {getattr(self, f.name)!r}"
                )
        d = self.decimation
        if not isinstance(d, int) or isinstance(d, bool) or d < 1:
            raise ValueError(
                f"decimation must be a whole number >= 1 (physics steps per control "
                f"step; 2 = 50 Hz control), got {d!r}"
            )
        if not isinstance(self.weights, RewardWeights):
            raise ValueError("weights must be a RewardWeights (set weights flat: vd=2)")
        if not isinstance(self.drone, quadrotor.DroneParams):
            raise ValueError(
                "drone must be a DroneParams (set its fields flat: mass=1)"
            )

    def params(
        self,
        fuzzy_systems: dict[str, Any] | None = None,
        scenario: str | Scenario = "easy",
    ) -> EnvParams:
        """The traced parameters these settings stand for, on ``scenario``'s tracks.

        Args:
            fuzzy_systems: {"mamdani": MamdaniSystem, "sugeno": SugenoSystem}
                replacing the default r_vd systems (either or both).
            scenario: the track family (a name of SCENARIOS or a Scenario).
        """
        systems = {m: vd_system(m, self.rules) for m in ("mamdani", "sugeno")}
        systems.update(fuzzy_systems or {})
        scalars = {name: getattr(self, name) for name in ENV_SCALARS}
        return as_arrays(
            EnvParams(
                track=get_scenario(scenario).track_params(),
                weights=self.weights.for_vd_mode(self.vd_mode),
                **systems,
                **scalars,
            )
        )


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def make_config(**overrides: Any) -> EnvConfig:
    """EnvConfig with overrides; reward weights (gate, final, die, dist, vd, center,
    gamma) and DroneParams fields may be given flat, e.g. make_config(gate=12.0).

    Raises:
        ValueError: for an unknown key; the message lists the valid ones.
    """
    env_fields = {f.name for f in dataclasses.fields(EnvConfig)}
    w_fields = {f.name for f in dataclasses.fields(RewardWeights)}
    d_fields = {f.name for f in dataclasses.fields(quadrotor.DroneParams)}
    env_kw, w_kw, d_kw = {}, {}, {}
    for k, v in overrides.items():
        if k in env_fields:
            env_kw[k] = v
        elif k in w_fields:
            w_kw[k] = v
        elif k in d_fields:
            d_kw[k] = v
        else:
            valid = sorted((env_fields - {"weights", "drone"}) | w_fields | d_fields)
            raise ValueError(f"unknown override {k!r}; valid choices: {valid}")
    for k, v in {**w_kw, **d_kw}.items():
        if not _is_number(v):
            raise ValueError(f"{k} must be a number, got {v!r}")
    cfg = EnvConfig(**env_kw)
    if w_kw:
        cfg = dataclasses.replace(cfg, weights=cfg.weights.replace(**w_kw))
    if d_kw:
        cfg = dataclasses.replace(cfg, drone=dataclasses.replace(cfg.drone, **d_kw))
    return cfg


def check_scenario_mix(scenarios: Sequence[str], contacts: str) -> None:
    """Runs of ``scenarios`` can share one program (one MJX model) under
    ``contacts``: MJX's contacts use the model's gate geoms, built for one opening,
    so scenarios of different gate sizes need ``contacts="analytic"`` (whose test
    scales the bars to each track's opening).

    Raises:
        ValueError: an unknown scenario, or the mix with MJX's contacts (naming the
        sizes and the way out).
    """
    sizes = {name: get_scenario(name).gate_diameter for name in scenarios}
    if len(set(sizes.values())) > 1 and contacts == "mjx":
        listed = ", ".join(f"{n} {d:g} m" for n, d in sizes.items())
        raise ValueError(
            f"runs of scenarios with different gates ({listed}) in one program need "
            "--env contacts=analytic (MJX's contacts use the model's gates, built for "
            "one size)"
        )


def resolved_env_items(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Every flat field `make_config` takes (EnvConfig's own, the reward weights, the
    drone's numbers) -> its value under ``overrides`` and today's defaults: what a
    run folder records, so that a later change of a default does not change what
    the folder means (`pinned_overrides`)."""
    cfg = make_config(**overrides)
    out: dict[str, Any] = {
        f.name: getattr(cfg, f.name)
        for f in dataclasses.fields(EnvConfig)
        if f.name not in ("weights", "drone")
    }
    out.update(
        {
            f.name: getattr(cfg.weights, f.name)
            for f in dataclasses.fields(RewardWeights)
        }
    )
    out.update(
        {
            f.name: getattr(cfg.drone, f.name)
            for f in dataclasses.fields(quadrotor.DroneParams)
            if _is_number(getattr(cfg.drone, f.name))
        }
    )
    return {k: float(v) if _is_number(v) else v for k, v in out.items()}


FIELDS_ADDED: dict[str, Any] = {
    "rules": "paper",
    "physics_model": "full",
    "vd_floor": 0.0,
}
"""`EnvConfig` fields added after run folders began recording `resolved_env_items`
-> the value every run had before the field existed: a folder that does not record
the field was trained with it (`pinned_overrides`)."""


def pinned_overrides(
    recorded: Mapping[str, Any], overrides: Mapping[str, Any]
) -> dict[str, Any]:
    """``overrides`` plus every value of ``recorded`` (`resolved_env_items` when the
    folder was written; ``{}`` for a folder that predates it) that today's defaults
    no longer give, and the `FIELDS_ADDED` value of each field it does not record:
    the overrides under which the folder's env is the one it was trained with.

    Raises:
        ValueError: ``recorded`` names a field this version no longer has.
    """
    now = resolved_env_items(overrides)
    recorded = {**FIELDS_ADDED, **recorded}
    drift = {k: v for k, v in recorded.items() if k not in now or now[k] != v}
    pinned = {**drift, **overrides}
    make_config(**pinned)  # an unknown (removed) field: ValueError naming it
    return pinned


ENV_PRESETS: dict[str, dict[str, Any]] = {
    # The paper's text taken literally where it is clear: episodes end on collision
    # only (a miss does not end them), r_vd is paid per step (its weight is ours: the
    # paper gives none) from the paper's rule table, the shaping distances are
    # straight to the gate centre.
    "paper-literal": {
        "miss_ends_episode": 0.0,
        "entry_offset": 0.0,
        "vd": 5.0,
        "vd_potential": 0.0,
        "vd_progress": 0.0,
        "rules": "paper",
    },
    # The defaults of the 2026-12-13 study (docs/RESULTS_ARCHIVE_2026-12-13.md):
    # a miss ends the episode; otherwise as paper-literal.
    "study-2026-12-13": {
        "miss_ends_episode": 1.0,
        "entry_offset": 0.0,
        "vd": 5.0,
        "vd_potential": 0.0,
        "vd_progress": 0.0,
        "rules": "paper",
    },
    # The defaults of 2026-12-15 to 2026-12-21: the paper's rule table, a metre back
    # paid as a metre of approach (docs/RESULTS_ARCHIVE_2026-12-21-paper-table.md).
    "defaults-2026-12-15": {
        "rules": "paper",
        "vd_retreat": 0.0,
        "contacts": "mjx",
    },
    # The defaults of 2026-12-21 to 2026-12-23: the monotone table, a metre back paid
    # as a metre of approach (docs/RESULTS_ARCHIVE_2026-12-23-afternoon.md).
    "defaults-2026-12-21": {
        "vd_retreat": 0.0,
        "contacts": "mjx",
    },
    # The defaults of the evening of 2026-12-23: half the retreat charge, MJX's
    # contacts (docs/RESULTS_ARCHIVE_2026-12-23-evening.md; the closed-form test is
    # the default since that night).
    "defaults-2026-12-23": {
        "contacts": "mjx",
    },
}
"""Named sets of env overrides (``fars-train --env-preset``, ``experiments.paper
--env-preset``); explicit ``--env`` items apply on top."""


def env_preset_items(name: str | None) -> list[str]:
    """``--env`` items (``FIELD=VALUE``) of a preset of `ENV_PRESETS` (None: none).

    Raises:
        ValueError: an unknown preset (lists the valid ones).
    """
    if name is None:
        return []
    if name not in ENV_PRESETS:
        raise ValueError(
            f"unknown env preset {name!r}; valid: {', '.join(ENV_PRESETS)}"
        )
    return [f"{k}={v}" for k, v in ENV_PRESETS[name].items()]


def parse_env_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["field=value", ...]`` (``--env``) -> make() overrides: numbers as numbers,
    true/false as booleans, anything else as text; validated by ``make_config``.

    Raises:
        ValueError: an item without ``=``, an unknown field (the message lists the
        valid ones) or an invalid choice.
    """
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"--env {item!r}: expected FIELD=VALUE")
        low = text.strip().lower()
        value: Any = text.strip()
        if low in ("true", "false"):
            value = low == "true"
        else:
            for kind in (int, float):
                try:
                    value = kind(text)
                    break
                except ValueError:
                    pass
        out[name.strip()] = value
    make_config(**out)
    return out


def _euler_to_quat(roll: jax.Array, pitch: jax.Array, yaw: jax.Array) -> jax.Array:
    """Z-Y-X Euler angles -> MuJoCo quaternion (w, x, y, z)."""
    cr, sr = jnp.cos(roll / 2), jnp.sin(roll / 2)
    cp, sp = jnp.cos(pitch / 2), jnp.sin(pitch / 2)
    cy, sy = jnp.cos(yaw / 2), jnp.sin(yaw / 2)
    return jnp.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


_STATE_FIELDS = ("time", "qpos", "qvel", "act", "ctrl", "qacc", "qacc_warmstart")


def approach_distance(
    p: jax.Array,
    target: jax.Array,
    normal: jax.Array,
    entry_offset: jax.Array,
    racing: jax.Array,
) -> jax.Array:
    """Distance to the target along a path that enters the gate from its front.

    On the entry side (or while hovering) it is ``|p - target|``; on the exit side of
    a gate, ``|p - e| + a`` through the entry point ``e = target - a n``, so shaping
    on it leads a drone behind the gate round to the front instead of to the centre
    from behind (``a = entry_offset``; ``a = 0`` is the straight distance).
    Args: p, target, normal (3,); entry_offset, racing (). Returns ().
    """
    straight = jnp.linalg.norm(p - target)
    behind = racing & (jnp.dot(p - target, normal) > 0.0)
    entry = target - entry_offset * normal
    around = jnp.linalg.norm(p - entry) + entry_offset
    return jnp.where(behind, around, straight)


class RacingEnv(brax_base.Env):
    """Zigzag gate racing with an MJX quadrotor (unbatched; vmap reset/step).

    Physics runs at 100 Hz (the model's timestep); the policy acts every
    ``dt = decimation * timestep`` s (default 1: one mjx.step per env step).
    ``reset(rng, params)`` and ``step(state, action, params)`` take an `EnvParams`
    pytree (traced); left out, the env's own (``default_params``, or those bound by
    ``with_params``) are used, so the Brax `Env` API works unchanged.
    """

    def __init__(
        self,
        scenario: str | Scenario = "easy",
        reward: str | int | jax.Array = "mamdani",
        config: EnvConfig | None = None,
    ):
        self._scenario = get_scenario(scenario)
        self._reward_idx = reward_index(reward)
        self._config = EnvConfig() if config is None else config
        self._params = self._config.params(scenario=self._scenario)
        self._mj_model = quadrotor.build_model(
            self._scenario.gate_diameter, self._config.drone
        )
        self._colliders = None
        physics_model = self._mj_model
        if self._config.contacts == "analytic":
            # MJX never sees a contact (its collision pipeline is skipped); the C
            # model keeps them, for the replay and the renderer. The gates are
            # mocap bodies, so the drone alone has the same dynamics.
            self._colliders = collision.colliders_from_model(self._mj_model)
            if self._config.physics_model == "lean":
                physics_model = quadrotor.build_drone_model(self._config.drone)
            else:
                physics_model = quadrotor.copy_model(self._mj_model)
            physics_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        # This process's first device, not MJX's default jax.devices()[0]: under
        # jax.distributed that is process 0's, which the others cannot address.
        device = jax.local_devices()[0]
        self._mjx_model = mjx.put_model(physics_model, device=device)
        # Uncommitted copies: states built eagerly (make_state) and under jit then
        # hit the same compiled step.
        self._data0 = jax.tree.map(
            lambda x: jnp.asarray(np.asarray(x)),
            mjx.make_data(self._mjx_model, device=device),
        )
        self._hover_ctrl = self._config.drone.hover_ctrl
        self._hover_action = quadrotor.hover_action(
            self._hover_ctrl, self._config.action_mapping
        )

    # ------------------------------------------------------------------ properties
    @property
    def scenario(self) -> Scenario:
        return self._scenario

    @property
    def config(self) -> EnvConfig:
        return self._config

    @property
    def params(self) -> EnvParams:
        """The parameters ``reset``/``step`` use when none are passed."""
        return self._params

    @property
    def default_params(self) -> EnvParams:
        """The parameters of ``config`` and the scenario (before any
        ``with_params``)."""
        return self._config.params(scenario=self._scenario)

    @property
    def reward_index(self) -> int | jax.Array:
        return self._reward_idx

    @property
    def mj_model(self):
        """The compiled mujoco.MjModel (C engine)."""
        return self._mj_model

    @property
    def mjx_model(self) -> mjx.Model:
        return self._mjx_model

    @property
    def dt(self) -> float:
        """Control period = decimation x physics timestep, s."""
        return self._config.decimation * float(self._mj_model.opt.timestep)

    @property
    def episode_length(self) -> int:
        return int(round(self._config.episode_seconds / self.dt))

    @property
    def observation_size(self) -> int:
        return sum(n for _, n in OBS_LAYOUT)

    @property
    def action_size(self) -> int:
        return 4

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def hover_action(self) -> float:
        """The normalized action (same on all four motors) that holds hover."""
        return self._hover_action

    def with_reward(self, reward: str | int | jax.Array) -> RacingEnv:
        """A copy using another formulation (name, index or traced int32 index)."""
        env = copy.copy(self)
        env._reward_idx = reward_index(reward)
        return env

    def with_params(self, params: EnvParams) -> RacingEnv:
        """A copy whose ``reset``/``step`` default to ``params`` (may be traced)."""
        env = copy.copy(self)
        env._params = params
        return env

    # ------------------------------------------------------------------- helpers
    def make_state(
        self,
        track: Track,
        pos: jax.Array,
        quat: jax.Array,
        vel: jax.Array,
        angvel: jax.Array,
        rng: jax.Array,
        params: EnvParams | None = None,
    ) -> brax_base.State:
        """A start state at a given pose on a given track (reset and tests use it).

        Args:
            track: the track.
            pos: (3,) world position, m. quat: (4,) MuJoCo quaternion (w, x, y, z).
            vel: (3,) world-frame linear velocity, m/s.
            angvel: (3,) body-frame angular velocity, rad/s.
            rng: key kept in info["rng"] (AutoReset draws the next episode from it).
            params: EnvParams (default: the env's).
        """
        params = self._params if params is None else params
        u = jnp.full((4,), self._hover_ctrl, jnp.float32)
        data = self._data0.replace(
            qpos=jnp.concatenate([pos, quat]).astype(jnp.float32),
            qvel=jnp.concatenate([vel, angvel]).astype(jnp.float32),
            ctrl=u,
            act=u,
        )
        if self._mjx_model.nmocap:  # the drone alone has no gates to place
            data = data.replace(mocap_pos=track.gate_pos, mocap_quat=track.gate_quat)
        zero_i = jnp.zeros((), jnp.int32)
        dist, off_axis = self._distances(track, pos, zero_i, zero_i, params)
        tgt, _ = self._target(track, zero_i, zero_i)
        info = {
            "track": track,
            "gate_index": zero_i,
            "gates_passed": zero_i,
            "phase": zero_i,
            "steps": zero_i,
            "prev_action": jnp.full((4,), self._hover_action, jnp.float32),
            "dist": dist,
            "off_axis": off_axis,
            "phi_vd": self._vd(params, dist, vel, pos, tgt, jnp.bool_(True)),
            "rng": rng,
            "truncation": jnp.zeros(()),
        }
        obs = self._obs(data, info)
        metrics = {k: jnp.zeros(()) for k in METRIC_KEYS}
        return brax_base.State(
            pipeline_state=data,
            obs=obs,
            reward=jnp.zeros(()),
            done=jnp.zeros(()),
            metrics=metrics,
            info=info,
        )

    def _target(self, track: Track, gate_index: jax.Array, phase: jax.Array):
        """Active target position and normal (the goal with the last gate's normal
        once hovering)."""
        last = track.num_gates - 1
        k = jnp.clip(gate_index, 0, last)
        normals = track.gate_normal
        hovering = phase == HOVER
        pos = jnp.where(hovering, track.goal_pos, track.gate_pos[k])
        nrm = jnp.where(hovering, normals[last], normals[k])
        return pos, nrm

    def _distances(self, track, p, gate_index, phase, params: EnvParams):
        """(approach distance, distance from the gate axis; 0 hovering) of position
        p for the active target, float32 ()."""
        tgt, nrm = self._target(track, gate_index, phase)
        racing = phase == RACING
        dist = approach_distance(p, tgt, nrm, params.entry_offset, racing)
        rel = p - tgt
        off_axis = jnp.linalg.norm(rel - nrm * jnp.dot(rel, nrm))
        off_axis = jnp.where(racing, off_axis, 0.0)
        return dist.astype(jnp.float32), off_axis.astype(jnp.float32)

    def _vd(self, params: EnvParams, dist, vel, p, target, racing) -> jax.Array:
        """Fuzzy R(approach distance, speed input) of this formulation, float32;
        while ``racing`` (bool, dist's shape) the distance is read as at least
        ``weights.vd_floor``."""
        dist = jnp.where(racing, jnp.maximum(dist, params.weights.vd_floor), dist)
        speed = vd_speed_input(self._config.vd_speed, vel, p, target)
        systems = (params.mamdani, params.sugeno)
        return vd_value(self._reward_idx, dist, speed, systems).astype(jnp.float32)

    def _obs(self, data: mjx.Data, info: dict[str, Any]) -> jax.Array:
        cfg = self._config
        track: Track = info["track"]
        p, quat = data.qpos[:3], data.qpos[3:7]
        R = collision.quat_to_mat(quat)
        Rt = R.T
        k, phase = info["gate_index"], info["phase"]
        tgt, nrm = self._target(track, k, phase)
        has_next = (k + 1 < track.num_gates) & (phase == RACING)
        nxt_gate, nxt_nrm = self._target(track, k + 1, phase)
        last = track.num_gates - 1
        nxt = jnp.where(has_next, nxt_gate, track.goal_pos)
        nxt_n = jnp.where(has_next, nxt_nrm, track.gate_normal[last])
        obs = jnp.concatenate(
            [
                Rt @ (tgt - p) / cfg.pos_scale,
                Rt @ nrm,
                Rt @ (nxt - p) / cfg.pos_scale,
                Rt @ nxt_n,
                Rt @ data.qvel[:3] / cfg.vel_scale,
                R.reshape(-1),
                data.qvel[3:6] / cfg.angvel_scale,
                info["prev_action"],
                phase.astype(jnp.float32)[None],
                p[2:3] / cfg.pos_scale,
            ]
        )
        obs = jnp.nan_to_num(obs, nan=0.0, posinf=cfg.obs_clip, neginf=-cfg.obs_clip)
        return jnp.clip(obs, -cfg.obs_clip, cfg.obs_clip).astype(jnp.float32)

    def _physics(self, d_prev: mjx.Data, action: jax.Array, track: Track):
        """``decimation`` mjx.steps holding one sanitised action. Returns (data,
        finite, touching, action, action_ok): ``touching`` is a contact on any of
        the physics steps (each judged on its pre-step state, `_touching`); a
        non-finite result keeps the last finite state's integrated fields (derived
        ones are recomputed by the next mjx.step, and AutoReset replaces a terminal
        state anyway) and ends the counting of contacts."""
        action_ok = jnp.all(jnp.isfinite(action))
        action = jnp.where(action_ok, action, 0.0)
        action = jnp.clip(action, -1.0, 1.0).astype(jnp.float32)
        cfg = self._config
        ctrl = quadrotor.action_to_ctrl(action, self._hover_ctrl, cfg.action_mapping)

        def substep(carry, _):
            d, finite, touching = carry
            nxt = mjx.step(self._mjx_model, d.replace(ctrl=ctrl))
            finite = (
                finite
                & jnp.all(jnp.isfinite(nxt.qpos))
                & jnp.all(jnp.isfinite(nxt.qvel))
                & jnp.all(jnp.isfinite(nxt.act))
                & jnp.all(jnp.isfinite(nxt.qacc_warmstart))
            )
            touching = touching | (self._touching(d, nxt, track) & finite)
            nxt = nxt.replace(
                **{
                    f: jnp.where(finite, getattr(nxt, f), getattr(d, f))
                    for f in _STATE_FIELDS
                }
            )
            return (nxt, finite, touching), None

        carry = (d_prev, jnp.asarray(True), jnp.asarray(False))
        if cfg.decimation == 1:  # the 100 Hz program as it always was: no loop
            carry, _ = substep(carry, None)
        else:  # one copy of mjx.step in the program, not decimation of them
            carry, _ = jax.lax.scan(substep, carry, None, length=cfg.decimation)
        data, finite, touching = carry
        return data, finite, touching, action, action_ok

    def _touching(self, d_prev: mjx.Data, data: mjx.Data, track: Track) -> jax.Array:
        """() bool: the drone touches the floor or a gate on the pre-step state
        (mjx.step finds contacts before it integrates; the analytic test looks at
        the same state, so both end the same episodes on the same steps). MJX's
        contacts use the model's gates; the analytic test the track's opening."""
        if self._colliders is None:
            # only drone-vs-(floor, gate) pairs exist (collision filtering)
            return jnp.any(data._impl.contact.dist < 0.0)
        gap = collision.clearance(
            self._colliders,
            d_prev.qpos[:3],
            d_prev.qpos[3:7],
            track.gate_pos,  # the mocap poses of a full model hold the same
            track.gate_quat,
            track.gate_radius,
        )
        return gap < 0.0

    def _gate_events(self, info, p_prev, p, touching, finite, params: EnvParams):
        """Pass / miss of the active gate on segment p_prev -> p (crossing its plane
        forward, inside / outside the opening), contacts (``touching``, from
        `_physics`), leaving the arena.
        Returns a dict of () bools: passed, miss, collision, oob, terminated."""
        track: Track = info["track"]
        k = jnp.clip(info["gate_index"], 0, track.num_gates - 1)
        g, yaw = track.gate_pos[k], track.gate_yaw[k]
        n = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), 0.0])
        lateral = jnp.stack([-jnp.sin(yaw), jnp.cos(yaw), 0.0])
        s_prev, s_now = jnp.dot(p_prev - g, n), jnp.dot(p - g, n)
        racing = info["phase"] == RACING
        crossed = racing & (s_prev < 0.0) & (s_now >= 0.0) & finite
        denom = s_prev - s_now
        t = jnp.where(crossed, s_prev / jnp.where(crossed, denom, 1.0), 0.0)
        p_cross = p_prev + t * (p - p_prev)
        half = track.gate_radius - params.pass_margin
        inside = (jnp.abs(jnp.dot(p_cross - g, lateral)) <= half) & (
            jnp.abs(p_cross[2] - g[2]) <= half
        )
        # Contacts are found on the state before each physics step: a frame touched
        # on the step whose centre crosses the plane was touched before the crossing
        # (with decimation > 1: during the control step), so that step is a
        # collision, neither a pass nor a miss.
        collision = touching & finite
        crossed = crossed & ~collision
        miss = crossed & ~inside
        low, high = jnp.asarray(ARENA_LOW), jnp.asarray(ARENA_HIGH)
        oob = (jnp.any(p < low) | jnp.any(p > high)) & finite
        miss_ends = miss & (params.miss_ends_episode > 0.5)
        return {
            "passed": crossed & inside,
            "miss": miss,
            "collision": collision,
            "oob": oob,
            "terminated": collision | miss_ends | oob | ~finite,
        }

    def _geometry(self, info, data, ev, new_k, new_phase, prm: EnvParams):
        """The step as the reward sees it (`StepGeometry`), with distances to the
        target active during the step, and the info entries re-based on the next
        target where a gate was passed (so the shaping never jumps)."""
        track, k, phase = info["track"], info["gate_index"], info["phase"]
        p, vel = data.qpos[:3], data.qvel[:3]
        dist, off_axis = self._distances(track, p, k, phase, prm)
        dist_new, off_new = self._distances(track, p, new_k, new_phase, prm)
        tgt, _ = self._target(track, k, phase)
        tgt_new, _ = self._target(track, new_k, new_phase)
        # Through the opening the drone is behind the gate it passed: that step's
        # progress is to the centre it flew through, not round to its front.
        straight = jnp.linalg.norm(p - tgt).astype(jnp.float32)
        dist = jnp.where(ev["passed"], straight, dist)
        # One (2,) fuzzy call: R for this step's target and for the next one.
        vd_now, vd_new = self._vd(
            prm,
            jnp.stack([dist, dist_new]),
            jnp.stack([vel, vel]),
            jnp.stack([p, p]),
            jnp.stack([tgt, tgt_new]),
            jnp.stack([phase == RACING, new_phase == RACING]),
        )
        geo = StepGeometry(
            passed=ev["passed"],
            terminated=ev["terminated"],
            hovering=new_phase == HOVER,
            dist=dist,
            dist_prev=info["dist"],
            off_axis=off_axis,
            off_axis_prev=info["off_axis"],
            vd=vd_now,
            vd_prev=info["phi_vd"],
            goal_dist=jnp.linalg.norm(p - track.goal_pos),
        )
        passed = ev["passed"]
        rebased = {
            "dist": jnp.where(passed, dist_new, dist),
            "off_axis": jnp.where(passed, off_new, off_axis),
            "phi_vd": jnp.where(passed, vd_new, vd_now),
        }
        return geo, rebased

    # --------------------------------------------------------------------- API
    def reset(self, rng: jax.Array, params: EnvParams | None = None) -> brax_base.State:
        """New track and start state: hovering U(1.5, 2.0) m before gate 0 at its
        height, facing it, with small uniform perturbations (EnvParams)."""
        prm = self._params if params is None else params
        k_track, k_pos, k_att, k_vel, k_w, k_next = jax.random.split(rng, 6)
        track = sample_track(k_track, prm.track)

        def uniform(key, scale):
            return jax.random.uniform(key, (3,), minval=-1.0, maxval=1.0) * scale

        pos = track.start_pos + uniform(k_pos, prm.start_pos_noise)
        tilt = jnp.deg2rad(prm.start_tilt_noise_deg)
        dyaw = jnp.deg2rad(prm.start_yaw_noise_deg)
        att = uniform(k_att, 1.0)
        quat = _euler_to_quat(
            att[0] * tilt, att[1] * tilt, track.start_yaw + att[2] * dyaw
        )
        vel = uniform(k_vel, prm.start_vel_noise)
        angvel = uniform(k_w, prm.start_angvel_noise)
        return self.make_state(track, pos, quat, vel, angvel, k_next, prm)

    def step(
        self,
        state: brax_base.State,
        action: jax.Array,
        params: EnvParams | None = None,
    ) -> brax_base.State:
        """One control step (dt s, `decimation` mjx.steps): physics -> gate events
        -> reward terms -> metrics. See docs/env.md for termination."""
        prm = self._params if params is None else params
        info, track = state.info, state.info["track"]
        d_prev: mjx.Data = state.pipeline_state
        data, finite, touching, action, action_ok = self._physics(d_prev, action, track)
        p_prev, p = d_prev.qpos[:3], data.qpos[:3]
        ev = self._gate_events(info, p_prev, p, touching, finite, prm)

        k, phase = info["gate_index"], info["phase"]
        new_k = k + ev["passed"].astype(jnp.int32)
        done_lap = (phase == RACING) & (new_k >= track.num_gates)
        new_phase = jnp.where(done_lap, HOVER, phase).astype(jnp.int32)
        geo, rebased = self._geometry(info, data, ev, new_k, new_phase, prm)
        terms = reward_terms(self._reward_idx, prm.weights, geo, self.dt)

        steps = info["steps"] + 1
        truncation = (steps >= self.episode_length) & ~ev["terminated"]
        gates_passed = info["gates_passed"] + ev["passed"].astype(jnp.int32)
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        new_info = {
            **info,
            "gate_index": new_k.astype(jnp.int32),
            "gates_passed": gates_passed,
            "phase": new_phase,
            "steps": steps,
            "prev_action": action,
            **rebased,
            "truncation": f32(truncation),
        }
        events = {
            "gates_passed": gates_passed,
            "collision": ev["collision"],
            "miss": ev["miss"],
            "out_of_bounds": ev["oob"],
            "nonfinite": ~finite,
            "nonfinite_action": ~action_ok,
            "success": gates_passed >= track.num_gates,
        }
        metrics = {REWARD_PREFIX + k_: v for k_, v in terms.items()}
        metrics.update({k_: f32(events[k_]) for k_ in EVENT_KEYS})
        return state.replace(
            pipeline_state=data,
            obs=self._obs(data, new_info),
            reward=jnp.nan_to_num(terms["total"]),
            done=f32(ev["terminated"] | truncation),
            metrics=metrics,
            info=new_info,
        )


def make(
    scenario: str | Scenario = "easy", reward: str | int = "mamdani", **overrides: Any
) -> RacingEnv:
    """Builds the racing environment.

    Args:
        scenario: "easy", "medium", "hard" (SCENARIOS) or a Scenario.
        reward: "nonfuzzy", "mamdani", "sugeno" (REWARDS) or an index into REWARDS.
        **overrides: EnvConfig, RewardWeights or DroneParams fields (see make_config).

    Raises:
        ValueError: unknown scenario, reward or override name (lists valid choices).
    """
    get_scenario(scenario)
    reward_index(reward)
    return RacingEnv(scenario, reward, make_config(**overrides))


__all__ = [
    "EnvConfig",
    "OBS_LAYOUT",
    "REWARDS",
    "RacingEnv",
    "make",
    "make_config",
    "observation_feature_names",
]
