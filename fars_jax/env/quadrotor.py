"""The quadrotor MuJoCo model: loading, per-scenario gate sizing, thrust mapping.

Parameters and their sources: docs/env.md.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import pathlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from fars_jax.env.scenarios import MAX_GATES

ASSET_NAME = "quadrotor.xml"
GRAVITY = 9.81
MOTOR_NAMES = ("thrust_fl", "thrust_fr", "thrust_rl", "thrust_rr")
DRONE_COLLISION_GEOMS = ("col_diag_a", "col_diag_b")
ACTION_MAPPINGS = ("hover", "affine")


@dataclasses.dataclass(frozen=True)
class DroneParams:
    """Physical parameters of the 5-inch racing quad (docs/env.md has the sources).

    Attributes:
        mass: total mass with battery, kg.
        inertia: principal moments of inertia (x, y, z), kg m^2.
        motor_xy: |x| = |y| of each motor in the body frame, m (X layout).
        thrust_max: maximum static thrust of one motor, N.
        kappa: rotor reaction torque per newton of thrust, N m / N.
        motor_tau: first-order motor time constant, s.
        linear_drag: linear drag on the world-frame velocity, N s / m.
        angular_drag: damping of the body rates, N m s / rad.
        gate_frame_radius: radius of the gate frame's capsule bars, m.
    """

    mass: float = 0.8
    inertia: tuple[float, float, float] = (3.0e-3, 3.0e-3, 5.0e-3)
    motor_xy: float = 0.099
    thrust_max: float = 8.0
    kappa: float = 0.016
    motor_tau: float = 0.03
    linear_drag: float = 0.3
    angular_drag: float = 2.0e-4
    gate_frame_radius: float = 0.025

    @property
    def hover_ctrl(self) -> float:
        """Normalized motor command (in [0, 1]) at which the four motors hold hover."""
        return self.mass * GRAVITY / (4.0 * self.thrust_max)

    @property
    def thrust_to_weight(self) -> float:
        return 4.0 * self.thrust_max / (self.mass * GRAVITY)


def asset_path() -> pathlib.Path:
    """Path of quadrotor.xml inside the installed fars_jax package (package data)."""
    ref = importlib.resources.files("fars_jax") / "assets" / ASSET_NAME
    return pathlib.Path(str(ref))


def _gate_bars(half: float) -> dict[str, np.ndarray]:
    """fromto of the 4 bars of a square frame whose bar centre lines sit at +-half."""
    h = half
    return {
        "top": np.array([0.0, -h, h, 0.0, h, h]),
        "bottom": np.array([0.0, -h, -h, 0.0, h, -h]),
        "left": np.array([0.0, h, -h, 0.0, h, h]),
        "right": np.array([0.0, -h, -h, 0.0, -h, h]),
    }


def _drone_spec(params: DroneParams) -> mujoco.MjSpec:
    """The asset's spec with ``params``' drone: mass, inertia, motor sites, thrust,
    motor lag, reaction torques."""
    spec = mujoco.MjSpec.from_file(str(asset_path()))
    drone = spec.body("drone")
    drone.mass = params.mass
    drone.inertia = np.asarray(params.inertia, dtype=np.float64)

    a = params.motor_xy
    for name, (sx, sy) in {
        "motor_fl": (1, 1),
        "motor_fr": (1, -1),
        "motor_rl": (-1, 1),
        "motor_rr": (-1, -1),
    }.items():
        spec.site(name).pos = np.array([sx * a, sy * a, 0.0])

    spin = {"thrust_fl": 1.0, "thrust_fr": -1.0, "thrust_rl": -1.0, "thrust_rr": 1.0}
    for act in spec.actuators:
        act.gainprm[0] = params.thrust_max
        act.dynprm[0] = params.motor_tau
        act.gear = np.array([0.0, 0.0, 1.0, 0.0, 0.0, spin[act.name] * params.kappa])
    return spec


def _set_drag(model: mujoco.MjModel, params: DroneParams) -> mujoco.MjModel:
    model.dof_damping[:3] = params.linear_drag
    model.dof_damping[3:6] = params.angular_drag
    return model


@functools.lru_cache(maxsize=16)
def _build_model_cached(gate_diameter: float, params: DroneParams) -> mujoco.MjModel:
    spec = _drone_spec(params)
    r = params.gate_frame_radius
    bars = _gate_bars(0.5 * gate_diameter + r)
    for g in range(MAX_GATES):
        for side, fromto in bars.items():
            geom = spec.geom(f"gate{g}_{side}")
            geom.fromto = fromto
            geom.size = np.array([r, 0.0, 0.0])

    return _set_drag(spec.compile(), params)


@functools.lru_cache(maxsize=16)
def _build_drone_model_cached(params: DroneParams) -> mujoco.MjModel:
    spec = _drone_spec(params)
    for body in [b for b in spec.bodies if b.name.startswith("gate")]:
        spec.delete(body)
    for geom in list(spec.geoms):  # the floor, the frames, the drone's own shapes
        spec.delete(geom)
    return _set_drag(spec.compile(), params)


def build_drone_model(params: DroneParams | None = None) -> mujoco.MjModel:
    """Compiles the drone alone: the asset's free body, its inertia (given, not from
    its geoms), motor sites, actuators and drag, with no gates and no geoms.

    The dynamics are `build_model`'s (the gates are mocap bodies and nothing here
    collides): what MJX integrates under ``contacts="analytic"``, whose closed-form
    test judges contacts from the track, so MJX's kinematics, inertia and velocity
    terms run over 2 bodies and no geoms instead of 10 bodies and 42 geoms.

    Returns:
        A fresh mujoco.MjModel (a copy, safe to edit).
    """
    params = DroneParams() if params is None else params
    return copy_model(_build_drone_model_cached(params))


def build_model(
    gate_diameter: float = 0.60, params: DroneParams | None = None
) -> mujoco.MjModel:
    """Compiles the quadrotor + 8 gates model for one gate opening.

    Args:
        gate_diameter: side of the square gate opening, m (inner edge of the frame).
        params: drone parameters; defaults to DroneParams().

    Returns:
        A fresh mujoco.MjModel (a copy, safe to edit).
    """
    params = DroneParams() if params is None else params
    return copy_model(_build_model_cached(float(gate_diameter), params))


def copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """An independent copy (MjModel's copy is deep)."""
    import copy

    return copy.copy(model)


def geom_ids(model: mujoco.MjModel, names: tuple[str, ...]) -> np.ndarray:
    return np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    )


def action_to_ctrl(
    action: jax.Array, hover_ctrl: float, mapping: str = "hover"
) -> jax.Array:
    """Maps normalized actions in [-1, 1] to motor commands in [0, 1] (x thrust_max).

    "hover" (default): piecewise linear, monotone, onto [0, 1] with a = 0 at hover:
        u = u_h (1 + a) for a < 0,  u = u_h + a (1 - u_h) for a >= 0.
    "affine": u = (a + 1) / 2 (a = 0 is half thrust, about 2 g with T/W ~ 4).

    Args:
        action: (..., 4) in [-1, 1] (clipped here).
        hover_ctrl: u_h, the hover command (DroneParams.hover_ctrl).
        mapping: one of ACTION_MAPPINGS (static).
    """
    a = jnp.clip(action, -1.0, 1.0)
    if mapping == "hover":
        return jnp.where(
            a < 0.0, hover_ctrl * (1.0 + a), hover_ctrl + a * (1 - hover_ctrl)
        )
    if mapping == "affine":
        return 0.5 * (a + 1.0)
    raise ValueError(f"unknown action mapping {mapping!r}; valid: {ACTION_MAPPINGS}")


def hover_action(hover_ctrl: float, mapping: str = "hover") -> float:
    """The normalized action that commands hover thrust on every motor."""
    if mapping == "hover":
        return 0.0
    if mapping == "affine":
        return 2.0 * hover_ctrl - 1.0
    raise ValueError(f"unknown action mapping {mapping!r}; valid: {ACTION_MAPPINGS}")
