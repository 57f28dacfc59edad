"""Procedural zigzag tracks: `sample_track(key, scenario) -> Track` (pure, jittable;
the scenario may be traced, `TrackParams`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from fars_jax.env.scenarios import (
    MAX_GATES,
    PARK_POS,
    Scenario,
    TrackParams,
    track_params,
)


@struct.dataclass
class Track:
    """One track. Gates beyond `num_gates` are parked at PARK_POS and ignored.

    Attributes:
        gate_pos: gate centres, world frame, m.                        (MAX_GATES, 3)
        gate_yaw: gate yaw about +z, rad; the gate normal (the forward
            crossing direction) is (cos yaw, sin yaw, 0).               (MAX_GATES,)
        num_gates: gates in use, int32.                                 ()
        gate_radius: half side of the square opening, m.                ()
        goal_pos: centre of the final hover goal, m.                    (3,)
        start_pos: nominal start position (before perturbation), m.     (3,)
        start_yaw: nominal start yaw (faces gate 0), rad.               ()
    """

    gate_pos: jax.Array
    gate_yaw: jax.Array
    num_gates: jax.Array
    gate_radius: jax.Array
    goal_pos: jax.Array
    start_pos: jax.Array
    start_yaw: jax.Array

    @property
    def gate_normal(self) -> jax.Array:
        """Unit gate normals, (MAX_GATES, 3)."""
        c, s = jnp.cos(self.gate_yaw), jnp.sin(self.gate_yaw)
        return jnp.stack([c, s, jnp.zeros_like(c)], axis=-1)

    @property
    def gate_quat(self) -> jax.Array:
        """Gate orientations as MuJoCo quaternions (w, x, y, z), (MAX_GATES, 4)."""
        h = 0.5 * self.gate_yaw
        z = jnp.zeros_like(h)
        return jnp.stack([jnp.cos(h), z, z, jnp.sin(h)], axis=-1)


def sample_track(key: jax.Array, scenario: str | Scenario | TrackParams) -> Track:
    """Samples a zigzag track of the scenario (Sahin et al., FARS).

    Gates run along +x from x = 0. Gate 0 and the last gate sit on y = 0; the inner
    gates alternate strictly between y > 0 and y < 0 (the side of gate 1 is random),
    |y| drawn from `lateral_choices` plus U(-jitter, jitter). Spacing, height and yaw
    are drawn per gate. The nominal start lies U(start_distance) before gate 0 along
    its normal, at its height, facing it; the goal lies `goal_distance` after the last
    gate along its normal, at its height.

    Args:
        key: PRNG key.
        scenario: a name in SCENARIOS, a Scenario, or its `TrackParams` (traced:
            a batch of runs may hold different scenarios).

    Returns:
        Track (unbatched); vmap over keys for many.
    """
    sc = track_params(scenario)
    G, n = MAX_GATES, sc.num_gates
    k_sp, k_h, k_yaw, k_lat, k_jit, k_side, k_start = jax.random.split(key, 7)

    def draw(k, choices, count):
        return choices[jax.random.randint(k, (G,), 0, count)]

    spacing = draw(k_sp, sc.spacing, sc.num_spacing)
    x = jnp.concatenate([jnp.zeros(1), jnp.cumsum(spacing[1:])])

    lat = draw(k_lat, sc.lateral, sc.num_lateral)
    lat = lat + jax.random.uniform(
        k_jit, (G,), minval=-sc.lateral_jitter, maxval=sc.lateral_jitter
    )
    first_side = jnp.where(jax.random.bernoulli(k_side), 1.0, -1.0)
    idx = jnp.arange(G)
    side = first_side * jnp.where(idx % 2 == 1, 1.0, -1.0)
    inner = (idx > 0) & (idx < n - 1)
    y = jnp.where(inner, side * lat, 0.0)

    z = draw(k_h, sc.heights, sc.num_heights)
    yaw_max = jnp.deg2rad(sc.yaw_max_deg)
    yaw = jax.random.uniform(k_yaw, (G,), minval=-yaw_max, maxval=yaw_max)

    used = idx < n
    pos = jnp.where(
        used[:, None], jnp.stack([x, y, z], axis=-1), jnp.asarray(PARK_POS)[None]
    )
    yaw = jnp.where(used, yaw, 0.0)

    normal = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), jnp.zeros(G)], axis=-1)
    d_start = jax.random.uniform(
        k_start, minval=sc.start_distance[0], maxval=sc.start_distance[1]
    )
    start_pos = pos[0] - d_start * normal[0]
    goal_pos = pos[n - 1] + sc.goal_distance * normal[n - 1]

    return Track(
        gate_pos=pos.astype(jnp.float32),
        gate_yaw=yaw.astype(jnp.float32),
        num_gates=jnp.asarray(n, jnp.int32),
        gate_radius=jnp.asarray(sc.gate_radius, jnp.float32),
        goal_pos=goal_pos.astype(jnp.float32),
        start_pos=start_pos.astype(jnp.float32),
        start_yaw=yaw[0].astype(jnp.float32),
    )
