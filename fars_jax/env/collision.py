"""Analytic drone-vs-world contact test: capsule segments in `jax.numpy`.

The MJX model's collision geometry is two drone capsules (the diagonals) against the
floor plane and 8 gates x 4 capsule bars. Any contact ends the episode, so the
dynamics never need a contact force: only "is anything touching" matters. MJX answers
that by running its full collision pipeline (68 contact slots, most of an MJX step's
cost, docs/PERFORMANCE.md). Here the same question is answered in closed form from
the same geoms (read from the compiled model, so a rescaled gate or a changed drone is
followed): segment-segment distance minus both radii for drone vs bar, the lowest
capsule end point minus its radius for the floor. `EnvConfig.contacts = "analytic"`
turns MJX's contacts off and uses this instead (tested to end the same episodes on
the same steps as MJX's contacts, tests/test_collision.py).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

DRONE_BODY = "drone"
GATE_BODY = "gate0"  # every gate has the same bars; their poses come from the mocaps


@flax.struct.dataclass
class Colliders:
    """Capsule segments in their bodies' frames.

    Attributes:
        drone: (C, 2, 3) end points of the drone's collision capsules (body frame).
        drone_radius: (C,) their radii.
        bars: (B, 2, 3) end points of one gate's bars (gate frame).
        bar_radius: (B,) their radii.
        opening_half: () the model's gate opening, half its side, m: the bars'
            centre lines sit at +-(opening_half + bar_radius), so a gate of
            another opening is the same bars scaled (`clearance`'s gate_radius).
    """

    drone: jax.Array
    drone_radius: jax.Array
    bars: jax.Array
    bar_radius: jax.Array
    opening_half: jax.Array


def _capsules_of(model: mujoco.MjModel, body: str, collidable) -> tuple:
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    ends, radii = [], []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != bid or not collidable(g):
            continue
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
            raise ValueError(
                f"analytic contacts handle capsules only; geom {g} of body {body!r} "
                f"is type {model.geom_type[g]} (use contacts=mjx)"
            )
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        half = rot.reshape(3, 3)[:, 2] * model.geom_size[g, 1]
        ends.append([model.geom_pos[g] - half, model.geom_pos[g] + half])
        radii.append(model.geom_size[g, 0])
    return np.asarray(ends, np.float32), np.asarray(radii, np.float32)


def colliders_from_model(model: mujoco.MjModel) -> Colliders:
    """The drone's capsules (contype set) and gate0's bars (conaffinity set).

    Raises:
        ValueError: a collidable geom is not a capsule, or the floor is not the
            z = 0 plane the floor test assumes.
    """
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    if (
        floor < 0
        or model.geom_type[floor] != mujoco.mjtGeom.mjGEOM_PLANE
        or np.any(model.geom_pos[floor] != 0.0)
    ):
        raise ValueError("analytic contacts need a floor plane named 'floor' at z = 0")
    drone, drone_r = _capsules_of(model, DRONE_BODY, lambda g: model.geom_contype[g])
    bars, bar_r = _capsules_of(model, GATE_BODY, lambda g: model.geom_conaffinity[g])
    # the frame is square about the gate's x axis: its centre lines at +-half
    half = float(np.max(np.abs(bars[..., 1:])))
    if not np.allclose(np.abs(bars[..., 1:]), half, atol=1e-6) or np.ptp(bar_r) > 0:
        raise ValueError(
            "analytic contacts need a square gate frame of equal bars centred on the "
            "gate's x axis (use contacts=mjx)"
        )
    return Colliders(
        drone=jnp.asarray(drone),
        drone_radius=jnp.asarray(drone_r),
        bars=jnp.asarray(bars),
        bar_radius=jnp.asarray(bar_r),
        # to the micrometre, so that it equals the scenario's gate radius in
        # float32 and a track of the model's own scenario scales its bars by 1
        opening_half=jnp.asarray(round(half - float(bar_r[0]), 6), jnp.float32),
    )


def segment_distance(a0, a1, b0, b1) -> jax.Array:
    """Distance between segments a0-a1 and b0-b1 ((..., 3) each -> (...)).

    Ericson, Real-Time Collision Detection, 5.1.9 (closest points of two segments),
    with the parallel and degenerate cases clamped rather than branched.
    """
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = jnp.sum(d1 * d1, -1)
    e = jnp.sum(d2 * d2, -1)
    f = jnp.sum(d2 * r, -1)
    c = jnp.sum(d1 * r, -1)
    b = jnp.sum(d1 * d2, -1)
    denom = a * e - b * b
    eps = 1e-12
    # s on the infinite lines (0 when parallel), then clamp, then t for that s,
    # then clamp t and recompute s for the clamped t
    s = jnp.where(
        denom > eps, jnp.clip((b * f - c * e) / jnp.maximum(denom, eps), 0, 1), 0
    )
    t = (b * s + f) / jnp.maximum(e, eps)
    t_clamped = jnp.clip(t, 0.0, 1.0)
    s = jnp.where(
        t == t_clamped, s, jnp.clip((b * t_clamped - c) / jnp.maximum(a, eps), 0.0, 1.0)
    )
    diff = (a0 + d1 * s[..., None]) - (b0 + d2 * t_clamped[..., None])
    return jnp.sqrt(jnp.sum(diff * diff, -1))


def quat_to_mat(q: jax.Array) -> jax.Array:
    """MuJoCo quaternions (..., 4) (w, x, y, z) -> rotation matrices (..., 3, 3)."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def clearance(
    col: Colliders,
    pos: jax.Array,
    quat: jax.Array,
    gate_pos: jax.Array,
    gate_quat: jax.Array,
    gate_radius: jax.Array | float | None = None,
) -> jax.Array:
    """The smallest signed distance between the drone and the world, m (< 0: contact).

    Args:
        pos, quat: (3,), (4,) the drone body's pose.
        gate_pos, gate_quat: (G, 3), (G, 4) the gates' (mocap) poses.
        gate_radius: () half the opening of these gates, m (may be traced: a
            track of another scenario than the model's); None: the model's.
    Returns: () float32.
    """
    drone = pos + col.drone @ quat_to_mat(quat).T  # (C, 2, 3) world
    floor = jnp.min(drone[..., 2], -1) - col.drone_radius  # (C,)
    rot = quat_to_mat(gate_quat)  # (G, 3, 3)
    bars = col.bars
    if gate_radius is not None:  # exactly 1 on the model's own opening
        r = col.bar_radius
        bars = bars * ((gate_radius + r) / (col.opening_half + r))[:, None, None]
    bars = gate_pos[:, None, None] + jnp.einsum("gij,bkj->gbki", rot, bars)
    dist = segment_distance(
        drone[:, None, None, 0],
        drone[:, None, None, 1],
        bars[None, ..., 0, :],
        bars[None, ..., 1, :],
    )  # (C, G, B)
    gap = dist - col.drone_radius[:, None, None] - col.bar_radius[None, None]
    return jnp.minimum(jnp.min(floor), jnp.min(gap)).astype(jnp.float32)
