"""Analytic contacts (fars_jax.env.collision) against MuJoCo's: the distance function,
random poses in the C engine, and flights where both env paths must end the same
episodes on the same steps."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from fars_jax.env import collision, make, quadrotor


def _brute_distance(a0, a1, b0, b1, n=801):
    s = np.linspace(0.0, 1.0, n)[:, None]
    pa = a0 + s * (a1 - a0)
    pb = b0 + s * (b1 - b0)
    return np.sqrt(((pa[:, None] - pb[None]) ** 2).sum(-1)).min()


def test_segment_distance_matches_a_dense_search():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(40, 4, 3)).astype(np.float32)
    # parallel, crossing and touching-at-an-end pairs besides random ones
    pts[0, 2:] = pts[0, :2] + np.float32([0.0, 0.3, 0.0])
    pts[1] = [[0, 0, 0], [1, 0, 0], [0.5, -1, 0.2], [0.5, 1, 0.2]]
    pts[2] = [[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 1, 0]]
    got = collision.segment_distance(*[jnp.asarray(pts[:, i]) for i in range(4)])
    want = [_brute_distance(*p) for p in pts]
    np.testing.assert_allclose(np.asarray(got), want, atol=2e-3)
    assert abs(float(got[1]) - 0.2) < 1e-6 and float(got[2]) < 1e-6


@pytest.mark.parametrize("diameter", [0.60, 0.45])
def test_clearance_agrees_with_mujoco_contacts_on_random_poses(diameter):
    """Poses scattered round a gate and over the floor: where MuJoCo (C) finds a
    contact the clearance is its deepest distance; where it finds none, >= 0."""
    model = quadrotor.build_model(diameter)
    data = mujoco.MjData(model)
    col = collision.colliders_from_model(model)
    rng = np.random.default_rng(1)
    gate = np.array([0.5, -0.2, 1.0])
    yaw = 0.7
    data.mocap_pos[:] = [0.0, 0.0, -10.0]
    data.mocap_pos[0] = gate
    data.mocap_quat[:] = [1.0, 0.0, 0.0, 0.0]
    data.mocap_quat[0] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    fn = jax.jit(collision.clearance)
    touching = 0
    for i in range(300):
        if i % 3 == 0:  # near the floor
            pos = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-0.05, 0.2)])
        else:  # around the frame
            pos = gate + rng.uniform(-0.5, 0.5, 3)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        data.qpos[:3], data.qpos[3:7] = pos, quat
        mujoco.mj_forward(model, data)
        gap = float(
            fn(
                col,
                jnp.asarray(pos, jnp.float32),
                jnp.asarray(quat, jnp.float32),
                jnp.asarray(data.mocap_pos, jnp.float32),
                jnp.asarray(data.mocap_quat, jnp.float32),
            )
        )
        if data.ncon:
            touching += 1
            deepest = min(data.contact[j].dist for j in range(data.ncon))
            assert gap == pytest.approx(deepest, abs=1e-5), (i, pos, quat)
        else:
            assert gap >= -1e-5, (i, gap)
    assert 40 < touching < 260  # both cases are exercised


def test_analytic_contacts_end_the_same_episodes_on_the_same_steps():
    """Flights aimed through, at and beside the first gate and at the floor, with
    noisy actions: collision and done step for step equal to MJX's contacts."""
    mjx_env = make("hard", "nonfuzzy")
    ana_env = make("hard", "nonfuzzy", contacts="analytic")
    n, steps = 48, 80
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    s0 = jax.vmap(mjx_env.reset)(keys)
    track = s0.info["track"]
    rng = np.random.default_rng(2)
    g = np.asarray(track.gate_pos[:, 0])
    target = g + rng.uniform(-0.45, 0.45, (n, 3)) * np.array([0.0, 1.0, 1.0])
    target[::6, 2] = -0.3  # some dive into the floor
    start = np.asarray(s0.pipeline_state.qpos[:, :3])
    vel = (target - start) / rng.uniform(0.4, 1.2, (n, 1))
    qvel = s0.pipeline_state.qvel.at[:, :3].set(jnp.asarray(vel, jnp.float32))
    actions = jnp.asarray(rng.uniform(-0.4, 0.4, (steps, n, 4)), jnp.float32)

    def rollout(env):
        """The flights from env's own reset (its Data is its model's) of the same
        keys, so the same tracks and starts, and the same start velocities."""
        start = jax.vmap(env.reset)(keys)
        start = start.replace(pipeline_state=start.pipeline_state.replace(qvel=qvel))

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, (s.metrics["collision"], s.done, s.pipeline_state.qpos)

        return jax.jit(lambda s: jax.lax.scan(body, s, actions)[1])(start)

    col_m, done_m, _ = map(np.asarray, rollout(mjx_env))
    col_a, done_a, qpos_a = map(np.asarray, rollout(ana_env))
    # the drone alone (physics_model="lean", the default) and the whole model with
    # MJX's contacts off integrate the same flights
    full = make("hard", "nonfuzzy", contacts="analytic", physics_model="full")
    col_f, done_f, qpos_f = map(np.asarray, rollout(full))
    np.testing.assert_array_equal(col_f, col_a)
    np.testing.assert_array_equal(done_f, done_a)
    np.testing.assert_allclose(qpos_f, qpos_a, atol=1e-5)
    # up to each flight's first end (after it, MJX's contact forces push the drone
    # back and the analytic path lets it through: the env is meant to be reset)
    live = np.cumsum(np.cumsum(done_m, 0), 0) <= 1
    np.testing.assert_array_equal(col_a[live], col_m[live])
    np.testing.assert_array_equal(done_a[live], done_m[live])
    crashed = (col_m * live).any(0)
    assert 10 < crashed.sum() < n - 5  # crashes and clean flights both happen


def test_analytic_contacts_turn_mjx_contacts_off_but_not_the_c_models():
    env = make("easy", "nonfuzzy", contacts="analytic")
    assert env.mjx_model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert not env.mj_model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    # MJX steps the drone alone; the C model (replay, renderer) keeps the gates
    assert (env.mjx_model.nbody, env.mjx_model.ngeom, env.mjx_model.nmocap) == (2, 0, 0)
    assert env.mj_model.nmocap == quadrotor.MAX_GATES
    full = make("easy", "nonfuzzy", contacts="analytic", physics_model="full")
    assert full.mjx_model.nbody == env.mj_model.nbody
    with pytest.raises(ValueError, match="physics_model.*lean.*full"):
        make("easy", "nonfuzzy", physics_model="drone")
    with pytest.raises(ValueError, match="contacts.*mjx.*analytic"):
        make("easy", "nonfuzzy", contacts="fast")


def test_the_drone_model_flies_as_the_whole_model_in_the_c_engine():
    """Under the same motor commands the drone alone and the drone among the gates
    (mocap bodies, contacts off) integrate to the same state, bit for bit."""
    whole = quadrotor.build_model(0.45)
    whole.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    alone = quadrotor.build_drone_model()
    assert (alone.nbody, alone.ngeom, alone.nu) == (2, 0, whole.nu)
    np.testing.assert_array_equal(alone.body_mass[1], whole.body_mass[1])
    np.testing.assert_array_equal(alone.body_inertia[1], whole.body_inertia[1])
    np.testing.assert_array_equal(alone.dof_damping, whole.dof_damping)
    a, b = mujoco.MjData(whole), mujoco.MjData(alone)
    for d in (a, b):
        d.qpos[2] = 1.0
        d.qvel[3:] = [0.5, -0.3, 0.2]
    rng = np.random.default_rng(0)
    for _ in range(300):
        a.ctrl[:] = b.ctrl[:] = rng.uniform(0.15, 0.35, 4)
        mujoco.mj_step(whole, a)
        mujoco.mj_step(alone, b)
    assert np.abs(a.qpos[:3] - [0.0, 0.0, 1.0]).max() > 0.1  # it flew somewhere
    np.testing.assert_array_equal(b.qpos, a.qpos)
    np.testing.assert_array_equal(b.qvel, a.qvel)
