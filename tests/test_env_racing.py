"""The racing environment: scripted flights, termination, AutoReset, batching.

Compiles are the cost on CPU (~15 s each), so the module shares two programs:
STEP3 (one step of 3 copies of a state, one per reward formulation, traced index)
and the 64-env AutoReset step.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fars_jax.env import REWARDS, SCENARIOS, AutoReset, Track, make
from fars_jax.env import quadrotor as quad
from fars_jax.env.collision import quat_to_mat
from fars_jax.env.racing import (
    HOVER,
    METRIC_KEYS,
    OBS_LAYOUT,
    RACING,
    observation_feature_names,
)
from fars_jax.env.scenarios import MAX_GATES, PARK_POS

ENV = make("easy", "nonfuzzy")
IDX3 = jnp.arange(3, dtype=jnp.int32)


@chex.assert_max_traces(n=1)
def _step_one(idx, state, action):
    return ENV.with_reward(idx).step(state, action)


STEP3 = jax.jit(jax.vmap(_step_one))
ENV_POT = make("easy", "nonfuzzy", vd_mode="potential", vd=5.0, vd_progress=0.0)
STEP3_POT = jax.jit(jax.vmap(lambda i, s, a: ENV_POT.with_reward(i).step(s, a)))
ENV_CLOSING = make("easy", "nonfuzzy", vd_speed="closing", vd=5.0, vd_progress=0.0)
STEP3_CLOSING = jax.jit(jax.vmap(lambda i, s, a: ENV_CLOSING.with_reward(i).step(s, a)))
ENV_FLOOR = make("easy", "nonfuzzy", vd_floor=2.0)
STEP3_FLOOR = jax.jit(jax.vmap(lambda i, s, a: ENV_FLOOR.with_reward(i).step(s, a)))


def make_track(gates, yaws=None, num_gates=None, radius=0.30) -> Track:
    """A hand-written track: gates (list of (x, y, z)), the rest parked."""
    n = len(gates) if num_gates is None else num_gates
    pos = np.tile(np.asarray(PARK_POS, np.float32), (MAX_GATES, 1))
    pos[: len(gates)] = gates
    yaw = np.zeros(MAX_GATES, np.float32)
    if yaws is not None:
        yaw[: len(yaws)] = yaws
    last = np.asarray(gates[n - 1], np.float32)
    goal = last + 1.5 * np.array([np.cos(yaw[n - 1]), np.sin(yaw[n - 1]), 0.0])
    return Track(
        gate_pos=jnp.asarray(pos),
        gate_yaw=jnp.asarray(yaw),
        num_gates=jnp.asarray(n, jnp.int32),
        gate_radius=jnp.asarray(radius, jnp.float32),
        goal_pos=jnp.asarray(goal, jnp.float32),
        start_pos=jnp.asarray(pos[0] - np.array([1.75, 0, 0]), jnp.float32),
        start_yaw=jnp.asarray(yaw[0]),
    )


TRACK = make_track([(0.0, 0.0, 1.0), (2.0, 1.0, 1.0), (4.0, -1.0, 1.0)])


def yaw_quat(yaw: float) -> jnp.ndarray:
    return jnp.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)], jnp.float32)


def start3(track, pos, vel, yaw=0.0):
    s = ENV.make_state(
        track,
        jnp.asarray(pos, jnp.float32),
        yaw_quat(yaw),
        jnp.asarray(vel, jnp.float32),
        jnp.zeros(3, jnp.float32),
        jax.random.PRNGKey(0),
    )
    return jax.tree.map(lambda x: jnp.stack([x] * 3), s)


def fly(state3, n_steps, actions=None, step=STEP3):
    """Steps the 3 copies with hover actions (or the given (T, 4) actions) until done.
    Returns the list of per-step states (numpy)."""
    hist = []
    for t in range(n_steps):
        a = jnp.zeros((3, 4)) if actions is None else jnp.tile(actions[t], (3, 1))
        state3 = step(IDX3, state3, a)
        hist.append(jax.tree.map(np.asarray, state3))
        if hist[-1].done[0]:
            break
    return hist


def first(hist, key):
    return np.array([h.metrics[key][0] for h in hist])


def test_api_sizes():
    assert ENV.action_size == 4
    assert ENV.dt == pytest.approx(0.01)
    assert ENV.episode_length == 1500
    assert ENV.observation_size == sum(n for _, n in OBS_LAYOUT) == 33
    names = observation_feature_names()
    assert len(names) == len(set(names)) == ENV.observation_size
    assert names[:2] == ("target_pos_body[0]", "target_pos_body[1]")
    assert names[12:15] == ("vel_body[0]", "vel_body[1]", "vel_body[2]")
    assert names[-2:] == ("phase", "height")
    shape = jax.eval_shape(ENV.reset, jax.random.PRNGKey(0)).obs.shape
    assert shape == (ENV.observation_size,)
    assert REWARDS == ("nonfuzzy", "mamdani", "sugeno")


def test_observation_layout_at_known_pose():
    s = ENV.make_state(
        TRACK,
        jnp.array([-1.0, 0.0, 1.0]),
        yaw_quat(0.0),
        jnp.array([1.0, 0.0, 0.0]),
        jnp.zeros(3),
        jax.random.PRNGKey(0),
    )
    o = np.asarray(s.obs)
    cfg = ENV.config
    np.testing.assert_allclose(o[0:3], [1.0 / cfg.pos_scale, 0, 0], atol=1e-6)
    np.testing.assert_allclose(o[3:6], [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(o[6:9], np.array([3.0, 1.0, 0.0]) / 2, atol=1e-6)
    np.testing.assert_allclose(o[12:15], [1 / cfg.vel_scale, 0, 0], atol=1e-6)
    np.testing.assert_allclose(o[15:24], np.eye(3).ravel(), atol=1e-6)
    np.testing.assert_allclose(o[27:31], ENV.hover_action)
    assert o[31] == 0.0 and o[32] == pytest.approx(0.5)
    # a body rotated by 90 deg yaw sees the gate at its right (-y)
    s = ENV.make_state(
        TRACK,
        jnp.array([-1.0, 0.0, 1.0]),
        yaw_quat(np.pi / 2),
        jnp.zeros(3),
        jnp.zeros(3),
        jax.random.PRNGKey(0),
    )
    np.testing.assert_allclose(s.obs[0:3], [0, -0.5, 0], atol=1e-6)


def test_reset_start_pose_and_metric_keys():
    s = jax.jit(ENV.reset)(jax.random.PRNGKey(1))
    tr = s.info["track"]
    p = s.pipeline_state.qpos[:3]
    assert float(jnp.abs(p - tr.start_pos).max()) <= ENV.config.start_pos_noise + 1e-6
    assert set(s.metrics) == set(METRIC_KEYS)
    assert set(s.info) >= {
        "track",
        "gate_index",
        "gates_passed",
        "phase",
        "steps",
        "prev_action",
        "dist",
        "off_axis",
        "phi_vd",
        "rng",
        "truncation",
    }
    assert s.pipeline_state.mocap_pos.shape == (0, 3)  # MJX steps the drone alone
    assert float(s.done) == 0.0


def test_under_mjx_contacts_the_models_gates_follow_the_track():
    """MJX's contacts need the gate geoms where the track's gates are: reset poses the
    model's mocap gates at them, and AutoReset again with each new track."""
    env = make("easy", "nonfuzzy", contacts="mjx")
    s = jax.jit(env.reset)(jax.random.PRNGKey(1))
    np.testing.assert_array_equal(s.pipeline_state.mocap_pos, s.info["track"].gate_pos)
    auto = AutoReset(env)
    s = jax.vmap(auto.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    old_track = np.asarray(s.info["track"].gate_pos)
    ps = s.pipeline_state
    s = s.replace(pipeline_state=ps.replace(qpos=ps.qpos.at[0, 2].set(10.0)))
    s1 = jax.tree.map(np.asarray, jax.jit(jax.vmap(auto.step))(s, jnp.zeros((2, 4))))
    assert s1.done[0] == 1.0 and s1.done[1] == 0.0
    assert not np.allclose(s1.info["track"].gate_pos[0], old_track[0])
    gates = s1.info["track"].gate_pos
    np.testing.assert_array_equal(s1.pipeline_state.mocap_pos, gates)


def test_flight_through_gate_centre_counts_a_pass_and_rebases():
    hist = fly(start3(TRACK, (-0.3, 0.0, 1.0), (3.0, 0.0, 0.0)), 25)
    gate = first(hist, "reward/gate")
    assert gate.sum() == pytest.approx(10.0) and (gate > 0).sum() == 1
    t = int(np.argmax(gate))
    h = hist[t]
    assert h.info["gate_index"][0] == 1 and h.metrics["gates_passed"][0] == 1
    assert not any(x.done[0] for x in hist)
    assert all(x.metrics["collision"][0] == 0 for x in hist)
    # the shaping never jumps at a pass: |r_dist| <= w_dist * (distance moved) + tiny
    # (up to the miss of gate 1 that this straight flight runs into: a miss does not
    # end the episode, and crossing outside costs the approach distance's jump)
    w = ENV.config.weights.dist
    misses = first(hist, "miss")
    until = int(np.argmax(misses)) if misses.any() else len(hist)
    assert until > t + 1
    rd = first(hist, "reward/dist")[:until]
    assert np.all(np.abs(rd) <= w * 3.2 * ENV.dt + 1e-4), rd
    # ... and the distance is re-based on gate 1 at the pass
    p = h.pipeline_state.qpos[0, :3]
    expect = np.linalg.norm(p - np.asarray(TRACK.gate_pos[1]))
    np.testing.assert_allclose(h.info["dist"][0], expect, rtol=1e-5)


def test_flight_through_yawed_gate_and_backwards_crossing():
    yaw = np.deg2rad(40.0)
    nrm = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    track = make_track([(0.0, 0.0, 1.0), (2.0, 1.0, 1.0)], yaws=[yaw, 0.0])
    start = np.array([0.0, 0.0, 1.0]) - 0.3 * nrm
    hist = fly(start3(track, start, 3.0 * nrm, yaw=yaw), 25)
    assert first(hist, "reward/gate").sum() == pytest.approx(10.0)
    # flying backwards through the opening is neither a pass nor a miss
    back = np.array([0.0, 0.0, 1.0]) + 0.3 * nrm
    hist = fly(start3(track, back, -3.0 * nrm, yaw=yaw), 25)
    assert first(hist, "reward/gate").sum() == 0.0
    assert first(hist, "miss").sum() == 0.0 and not hist[-1].done[0]


def test_flight_beside_gate_is_a_miss_that_does_not_end_the_episode():
    """By default (the paper's rule) only collisions end episodes: the miss is
    reported, costs no `die`, and the approach distance jumps (the drone is now behind
    the gate, so its distance runs round through the entry point)."""
    hist = fly(start3(TRACK, (-0.3, 0.8, 1.0), (3.0, 0.0, 0.0)), 25)
    t = int(np.argmax(first(hist, "miss")))
    h = hist[t]
    assert h.metrics["miss"][0] == 1.0 and first(hist, "miss").sum() == 1.0
    assert h.done[0] == 0.0 and h.metrics["reward/die"][0] == 0.0
    assert h.metrics["collision"][0] == 0.0 and h.metrics["gates_passed"][0] == 0.0
    # nonfuzzy: crossing outside the opening costs the jump of the approach distance
    assert h.metrics["reward/dist"][0] < -ENV.config.weights.dist * 1.0


def test_flight_into_frame_is_a_collision():
    hist = fly(start3(TRACK, (-0.5, 0.33, 1.0), (3.0, 0.0, 0.0)), 30)
    last = hist[-1]
    assert last.done[0] == 1.0
    assert last.metrics["collision"][0] == 1.0 and last.metrics["miss"][0] == 0.0
    assert last.metrics["reward/die"][0] == -ENV.config.weights.die
    # top bar
    hist = fly(start3(TRACK, (-0.5, 0.0, 1.33), (3.0, 0.0, 0.0)), 30)
    assert hist[-1].metrics["collision"][0] == 1.0


def test_frame_contact_on_the_crossing_step_is_a_collision_not_a_pass():
    """At 15 m/s (15 cm a step) an arm can touch the frame on the very step whose
    centre crosses the plane inside the opening: a crash, so no gate reward, no
    gate counted, no miss. Nearer the centre the same flight is a clean pass."""
    hist = fly(start3(TRACK, (-0.5, 0.22, 1.0), (15.0, 0.0, 0.0)), 6)
    t = int(np.argmax(first(hist, "collision")))
    h = hist[t]
    p_prev, p = hist[t - 1].pipeline_state.qpos[0, :3], h.pipeline_state.qpos[0, :3]
    assert p_prev[0] < 0.0 <= p[0]  # the centre crossed the plane on this step
    assert abs(float(p[1])) < float(TRACK.gate_radius) - ENV.config.pass_margin
    assert h.done[0] == 1.0 and h.metrics["reward/die"][0] == -ENV.config.weights.die
    assert first(hist, "reward/gate").sum() == 0.0 and first(hist, "miss").sum() == 0.0
    assert h.metrics["gates_passed"][0] == 0.0
    clean = fly(start3(TRACK, (-0.5, 0.10, 1.0), (15.0, 0.0, 0.0)), 6)
    assert first(clean, "reward/gate").sum() > 0
    assert first(clean, "collision").sum() == 0


def test_floor_contact_terminates():
    hist = fly(start3(TRACK, (-1.5, 0.0, 0.3), (0.0, 0.0, -3.0)), 30)
    assert hist[-1].metrics["collision"][0] == 1.0 and hist[-1].done[0] == 1.0


def test_last_gate_switches_to_hover_phase():
    track = make_track([(0.0, 0.0, 1.0)], num_gates=1)
    hist = fly(start3(track, (-0.3, 0.0, 1.0), (2.0, 0.0, 0.0)), 40)
    t = int(np.argmax(first(hist, "reward/gate")))
    assert hist[t].info["phase"][0] == HOVER and hist[t - 1].info["phase"][0] == RACING
    assert (
        first(hist, "success")[t:].min() == 1.0
        and first(hist, "success")[:t].max() == 0
    )
    assert np.all(first(hist, "reward/final")[t:] > 0)
    assert np.all(first(hist, "reward/final")[:t] == 0)
    assert hist[-1].obs[0, 31] == 1.0  # phase in the observation
    assert not hist[-1].done[0]


def _env_vd(d: float, v: float, method: str) -> float:
    """The fuzzy layer's R(d, v) with the rule table the test envs use (EnvConfig's
    default, ``rules``)."""
    from fars_jax.fuzzy import vd_reward, vd_system

    system = vd_system(method, ENV.config.rules)
    return float(
        vd_reward(jnp.asarray(d), jnp.asarray(v), method=method, system=system)
    )


def test_formulations_differ_only_in_distance_term():
    """Same state and actions for idx 0, 1, 2 (traced): identical physics and terms
    except reward/dist (nonfuzzy) vs reward/vd (mamdani, sugeno)."""
    rng = np.random.default_rng(0)
    acts = np.concatenate([np.zeros((12, 4)), rng.uniform(-0.3, 0.3, (10, 4))])
    hist = fly(start3(TRACK, (-0.3, 0.0, 1.0), (3.0, 0.0, 0.0)), 22, jnp.asarray(acts))
    assert first(hist, "reward/gate").sum() > 0  # the flight includes a pass
    w = ENV.config.weights
    for h in hist:
        m = h.metrics
        np.testing.assert_array_equal(
            h.pipeline_state.qpos[0], h.pipeline_state.qpos[1]
        )
        np.testing.assert_array_equal(
            h.pipeline_state.qpos[0], h.pipeline_state.qpos[2]
        )
        for key in METRIC_KEYS:
            if key not in ("reward/dist", "reward/vd", "reward/total"):
                np.testing.assert_array_equal(m[key], m[key][0], err_msg=key)
        assert m["reward/vd"][0] == 0.0 and np.all(m["reward/dist"][1:] == 0.0)
        rest = m["reward/total"] - m["reward/dist"] - m["reward/vd"]
        np.testing.assert_allclose(rest, rest[0], atol=1e-6)
    # the fuzzy term is the fuzzy layer's R(d, |v|) paid as RewardWeights say: per
    # step (vd R dt), as a potential, and per metre of approach (the default,
    # vd_progress R (d_prev - d)); here in front of the gate, so d is straight
    h, prev = hist[5], hist[4]
    k = prev.info["gate_index"][0]
    p = h.pipeline_state.qpos[0, :3]
    d = np.linalg.norm(p - np.asarray(TRACK.gate_pos[k]))
    v = np.linalg.norm(h.pipeline_state.qvel[0, :3])
    assert w.vd_progress > 0 and ENV.config.vd_mode == "per_step"
    for i, method in ((1, "mamdani"), (2, "sugeno")):
        now = _env_vd(d, v, method)
        expect = (
            w.vd * now * ENV.dt
            + w.vd_potential * (w.gamma * now - float(prev.info["phi_vd"][i]))
            + w.vd_progress * now * (float(prev.info["dist"][i]) - d)
        )
        np.testing.assert_allclose(h.info["phi_vd"][i], now, rtol=1e-4)
        np.testing.assert_allclose(
            h.metrics["reward/vd"][i], expect, rtol=1e-3, atol=1e-6
        )
    # Phi_vd is re-based on the next gate at a pass
    j, k_new = _first_pass(hist)
    np.testing.assert_allclose(
        hist[j].info["phi_vd"][1], _mamdani_at(hist[j], k_new), rtol=1e-4
    )
    assert np.any(first(hist, "reward/dist") != 0.0)


def _first_pass(hist):
    """(index of the first step with a gate pass for copy 1, its new gate index)."""
    j = [j for j, x in enumerate(hist) if x.metrics["reward/gate"][1] > 0][0]
    return j, int(hist[j].info["gate_index"][1])


def _mamdani_at(h, gate):
    """Mamdani r_vd of copy 1 of state h w.r.t. TRACK's gate ``gate``."""
    p = h.pipeline_state.qpos[1, :3]
    v = np.linalg.norm(h.pipeline_state.qvel[1, :3])
    d = np.linalg.norm(p - np.asarray(TRACK.gate_pos[gate]))
    return _env_vd(d, v, "mamdani")


def test_potential_vd_mode_rebases_phi_at_a_pass():
    """vd_mode="potential": the step pays w_vd (gamma R(s_t) - R(s_{t-1})) and, at a
    gate pass, Phi_vd is re-based on the next gate (so the next step's difference is
    taken w.r.t. one target)."""
    rng = np.random.default_rng(0)
    acts = np.concatenate([np.zeros((12, 4)), rng.uniform(-0.3, 0.3, (10, 4))])
    s3 = start3(TRACK, (-0.3, 0.0, 1.0), (3.0, 0.0, 0.0))
    hist = fly(s3, 22, jnp.asarray(acts), step=STEP3_POT)
    w = ENV_POT.config.weights
    j, k_new = _first_pass(hist)
    np.testing.assert_allclose(
        hist[j].info["phi_vd"][1], _mamdani_at(hist[j], k_new), rtol=1e-4
    )
    h, prev = hist[j + 1], hist[j]
    k = int(prev.info["gate_index"][1])
    expect = w.vd * (w.gamma * _mamdani_at(h, k) - float(prev.info["phi_vd"][1]))
    np.testing.assert_allclose(h.metrics["reward/vd"][1], expect, rtol=1e-4, atol=1e-6)
    assert h.metrics["reward/dist"][1] == 0.0


@pytest.mark.parametrize("vel", [(-3.0, 0.0, 0.0), (2.0, 2.0, 0.0)], ids=["away", "on"])
def test_closing_speed_feeds_r_vd_the_velocity_towards_the_target(vel):
    """vd_speed="closing": r_vd sees max(0, v . unit(target - p)), not |v|; moving
    away from the gate reads as hovering, sideways motion does not count."""
    s3 = start3(TRACK, (-1.5, 0.0, 1.0), vel)
    (h,) = fly(s3, 1, step=STEP3_CLOSING)
    (plain,) = fly(s3, 1)
    p, v = h.pipeline_state.qpos[1, :3], h.pipeline_state.qvel[1, :3]
    to_gate = np.asarray(TRACK.gate_pos[0]) - p
    d = np.linalg.norm(to_gate)
    closing = max(float(v @ to_gate / d), 0.0)
    assert closing < 0.9 * np.linalg.norm(v)  # the two inputs differ here
    w = ENV_CLOSING.config.weights
    for i, method in ((1, "mamdani"), (2, "sugeno")):
        r = _env_vd(d, closing, method)
        np.testing.assert_allclose(h.metrics["reward/vd"][i], w.vd * r * ENV.dt, 1e-4)
    # the physics is the same; only the fuzzy input changed
    np.testing.assert_array_equal(h.pipeline_state.qpos, plain.pipeline_state.qpos)
    assert h.metrics["reward/vd"][1] != plain.metrics["reward/vd"][1]
    with pytest.raises(ValueError, match="valid choices: speed, closing"):
        make("easy", "mamdani", vd_speed="radial")


def test_vd_floor_reads_the_last_metres_before_a_gate_as_the_floor():
    """weights.vd_floor: while racing the fuzzy system reads the approach distance
    as at least the floor (R 0.8 m before the gate is R at 2 m); the physics, the
    distance the progress is paid on and non-fuzzy's reward do not change."""
    s3 = start3(TRACK, (-0.8, 0.0, 1.0), (2.0, 0.0, 0.0))
    (h,) = fly(s3, 1, step=STEP3_FLOOR)
    (plain,) = fly(s3, 1)
    np.testing.assert_array_equal(h.pipeline_state.qpos, plain.pipeline_state.qpos)
    np.testing.assert_array_equal(h.info["dist"], plain.info["dist"])
    assert float(h.info["dist"][1]) < 1.0  # inside the floor
    assert h.reward[0] == plain.reward[0]  # nonfuzzy: no fuzzy term
    for i, method in ((1, "mamdani"), (2, "sugeno")):
        speed = float(np.linalg.norm(h.pipeline_state.qvel[i, :3]))
        near = _env_vd(float(plain.info["dist"][i]), speed, method)
        np.testing.assert_allclose(plain.info["phi_vd"][i], near, rtol=1e-5)
        np.testing.assert_allclose(
            h.info["phi_vd"][i], _env_vd(2.0, speed, method), rtol=1e-5
        )
        assert abs(_env_vd(2.0, speed, method) - near) > 1e-3  # the floor matters
        assert h.metrics["reward/vd"][i] != plain.metrics["reward/vd"][i]
    # hovering (the goal's distance), the floor is not applied
    env = ENV_FLOOR.with_reward(1)
    args = (jnp.full(3, 2.0), jnp.zeros(3), jnp.array([0.5, 0.0, 0.0]))
    hover = env._vd(env.params, jnp.float32(0.5), *args, jnp.bool_(False))
    racing = env._vd(env.params, jnp.float32(0.5), *args, jnp.bool_(True))
    at_floor = env._vd(env.params, jnp.float32(2.0), *args, jnp.bool_(False))
    assert racing == at_floor and hover != racing


def test_nonfinite_action_and_state_never_poison():
    s3 = start3(TRACK, (-1.5, 0.0, 1.0), (0.0, 0.0, 0.0))
    out = jax.tree.map(
        np.asarray, STEP3(IDX3, s3, jnp.full((3, 4), jnp.nan, jnp.float32))
    )
    assert np.all(out.metrics["nonfinite_action"] == 1.0)
    assert np.all(np.isfinite(out.obs)) and np.all(np.isfinite(out.reward))
    np.testing.assert_array_equal(out.info["prev_action"], 0.0)
    bad = s3.replace(
        pipeline_state=s3.pipeline_state.replace(
            qvel=s3.pipeline_state.qvel.at[:, 3:].set(3e38)
        )
    )
    out = jax.tree.map(np.asarray, STEP3(IDX3, bad, jnp.zeros((3, 4))))
    assert np.all(out.metrics["nonfinite"] == 1.0) and np.all(out.done == 1.0)
    for x in (out.obs, out.reward, out.pipeline_state.qpos, out.pipeline_state.qvel):
        assert np.all(np.isfinite(x))


def test_no_retracing():
    """STEP3 is traced once for the whole module (chex.assert_max_traces(n=1) on the
    stepped function): new states, tracks and actions of the same shapes reuse it."""
    track = make_track([(0.5, 0.0, 1.5), (2.0, -1.0, 0.5)], yaws=[0.1, -0.2])
    for pos in ((-1.0, 0.2, 1.0), (-0.5, 0.0, 1.4)):
        s3 = start3(track, pos, (0.5, 0.0, 0.0))
        a = jax.random.uniform(jax.random.PRNGKey(len(pos)), (3, 4), minval=-1.0)
        STEP3(IDX3, STEP3(IDX3, s3, a), a)


def test_64_envs_autoreset_random_actions_stay_finite():
    env = AutoReset(ENV)
    n, steps = 64, 40
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    s = reset(jax.random.split(jax.random.PRNGKey(0), n))
    old_track = np.asarray(s.info["track"].gate_pos)
    old_rng = np.asarray(s.info["rng"])
    # env 0 leaves the arena at once, env 1 hits the time limit, env 2 gets NaN
    ps = s.pipeline_state
    s = s.replace(
        pipeline_state=ps.replace(qpos=ps.qpos.at[0, 2].set(10.0)),
        info={**s.info, "steps": s.info["steps"].at[1].set(ENV.episode_length - 1)},
    )
    a = jax.random.uniform(jax.random.PRNGKey(1), (n, 4), minval=-1, maxval=1)
    s1 = jax.tree.map(np.asarray, step(s, a.at[2].set(jnp.nan)))
    assert s1.done[0] == 1.0 and s1.metrics["out_of_bounds"][0] == 1.0
    assert s1.reward[0] <= -ENV.config.weights.die + 1.0
    assert s1.info["truncation"][0] == 0.0
    assert s1.done[1] == 1.0 and s1.info["truncation"][1] == 1.0
    assert s1.metrics["reward/die"][1] == 0.0
    assert s1.metrics["nonfinite_action"][2] == 1.0
    for i in (0, 1):  # a new track and start state, counters reset
        assert not np.allclose(s1.info["track"].gate_pos[i], old_track[i])
        assert s1.info["steps"][i] == 0 and s1.info["gate_index"][i] == 0
        assert not np.array_equal(s1.info["rng"][i], old_rng[i])
    assert np.all(s1.info["steps"][2:] == 1)
    np.testing.assert_array_equal(s1.info["track"].gate_pos[2:], old_track[2:])

    keys = jax.random.split(jax.random.PRNGKey(2), steps)
    s = jax.tree.map(jnp.asarray, s1)
    dones = 0.0
    for k in keys:
        s = step(s, jax.random.uniform(k, (n, 4), minval=-1.0, maxval=1.0))
        dones += float(s.done.sum())
    for x in (s.obs, s.reward, s.pipeline_state.qpos, s.pipeline_state.qvel):
        assert bool(jnp.all(jnp.isfinite(x)))
    assert float(jnp.abs(s.obs).max()) <= ENV.config.obs_clip
    assert dones < n * steps  # not everything dies at once
    assert float(s.metrics["nonfinite"].sum()) == 0.0


def test_unknown_names_raise_value_error_listing_choices():
    with pytest.raises(ValueError, match="easy.*medium.*hard"):
        make("extreme", "mamdani")
    with pytest.raises(ValueError, match="nonfuzzy.*mamdani.*sugeno"):
        make("easy", "fuzzy")
    with pytest.raises(ValueError, match="nonfuzzy.*mamdani.*sugeno"):
        ENV.with_reward("tsk")
    with pytest.raises(ValueError, match="out of range"):
        ENV.with_reward(3)
    with pytest.raises(ValueError, match="episode_seconds"):
        make("easy", "mamdani", bogus=1.0)
    with pytest.raises(ValueError, match="hover"):
        make("easy", "mamdani", action_mapping="rates")
    assert set(SCENARIOS) == {"easy", "medium", "hard"}


def test_with_reward_and_overrides():
    wrapped = AutoReset(ENV).with_reward("mamdani")
    assert isinstance(wrapped, AutoReset) and wrapped.env.reward_index == 1
    assert wrapped.episode_length == ENV.episode_length and wrapped.dt == ENV.dt
    env = ENV.with_reward("sugeno")
    assert env.reward_index == 2 and ENV.reward_index == 0
    assert ENV.with_reward(1).reward_index == 1
    env = make("hard", "mamdani", gate=12.0, episode_seconds=5.0, mass=0.75)
    assert env.config.weights.gate == 12.0
    assert env.episode_length == 500
    assert env.config.drone.mass == 0.75
    assert env.scenario.gate_diameter == 0.45


def make_expert(env, v_ref=2.0, lookahead=0.8):
    """A hand-written geometric controller (tests only): fly to a point 0.7 m before
    the active gate, slow down, then along the gate axis through it; after the last
    gate, hover at the goal. Velocity loop -> thrust vector -> attitude PD -> mixer."""
    p = env.config.drone
    a, kap = p.motor_xy, p.kappa
    mixer = np.array(  # (collective, tau_x, tau_y, tau_z) from (FL, FR, RL, RR)
        [[1, 1, 1, 1], [a, -a, a, -a], [-a, -a, a, a], [kap, -kap, -kap, kap]]
    )
    unmix = jnp.asarray(np.linalg.inv(mixer), jnp.float32)
    inertia = jnp.asarray(p.inertia)
    wn = jnp.array([15.0, 15.0, 5.0])
    k_att, k_rate = inertia * wn**2, 2 * 0.8 * wn * inertia
    u_h = p.hover_ctrl

    def policy(state):
        d, info = state.pipeline_state, state.info
        tr = info["track"]
        pos, v, w = d.qpos[:3], d.qvel[:3], d.qvel[3:6]
        R = quat_to_mat(d.qpos[3:7])
        k = jnp.clip(info["gate_index"], 0, tr.num_gates - 1)
        hovering = info["phase"] == HOVER
        g, yaw = tr.gate_pos[k], tr.gate_yaw[k]
        n = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), 0.0])
        s = jnp.dot(pos - g, n)
        rho = jnp.linalg.norm((pos - g) - n * s)
        approach = g - 0.7 * n
        lam = jnp.where(s > -0.3, 1.0, jnp.clip((0.35 - rho) / 0.25, 0.0, 1.0))
        axis = g + n * jnp.minimum(s + lookahead, 0.6)
        carrot = jnp.where(hovering, tr.goal_pos, lam * axis + (1 - lam) * approach)
        err = carrot - pos
        slow = jnp.where(
            lam < 1.0, jnp.clip(jnp.linalg.norm(approach - pos) / 0.6, 0.3, 1.0), 1.0
        )
        v_des = v_ref * slow * err / jnp.maximum(jnp.linalg.norm(err), 1e-3)
        v_des = jnp.where(hovering, 1.5 * err, v_des)
        acc = 4.0 * (v_des - v) + jnp.array([0.0, 0.0, quad.GRAVITY])
        acc = acc.at[2].add(jnp.where(hovering, 0.0, 3.0 * err[2]))
        force = p.mass * acc
        zb = force / jnp.linalg.norm(force)
        psi = jnp.where(hovering, tr.gate_yaw[tr.num_gates - 1], yaw)
        yb = jnp.cross(zb, jnp.stack([jnp.cos(psi), jnp.sin(psi), 0.0]))
        yb = yb / jnp.linalg.norm(yb)
        Rd = jnp.stack([jnp.cross(yb, zb), yb, zb], axis=1)
        E = 0.5 * (Rd.T @ R - R.T @ Rd)
        tau = -k_att * jnp.array([E[2, 1], E[0, 2], E[1, 0]]) - k_rate * w
        thrust = unmix @ jnp.concatenate([jnp.dot(force, R[:, 2])[None], tau])
        u = jnp.clip(thrust / p.thrust_max, 0.0, 1.0)
        return jnp.where(u < u_h, u / u_h - 1.0, (u - u_h) / (1 - u_h))  # inverse map

    return policy


def test_expert_controller_completes_easy_tracks():
    """The env is solvable as specified: a hand-written controller passes all 6 gates
    of sampled Easy tracks without contact, then hovers at the goal; every formulation
    pays it far more than the gate bonuses alone."""
    policy = jax.jit(jax.vmap(make_expert(ENV)))
    keys = jax.random.split(jax.random.PRNGKey(11), 3)
    s3 = jax.jit(jax.vmap(ENV.reset))(keys)
    total = np.zeros(3)
    for _ in range(1100):
        s3 = STEP3(IDX3, s3, policy(s3))
        total += np.asarray(s3.reward)
        assert not np.any(np.asarray(s3.done))
    m = jax.tree.map(np.asarray, s3.metrics)
    np.testing.assert_array_equal(m["gates_passed"], 6.0)
    np.testing.assert_array_equal(m["success"], 1.0)
    assert np.all(np.asarray(s3.info["phase"]) == HOVER)
    assert np.all(total > 6 * ENV.config.weights.gate + 5.0), total


def test_autoreset_step_from_restarts_done_envs_from_the_given_state():
    """step_from (the trainer's path): a finished env takes `fresh`'s obs, physics and
    info but keeps the terminal step's reward, done and truncation; the others step
    on. step (the Brax API) is step_from with a reset drawn from info["rng"]."""
    env = AutoReset(ENV)
    n = 4
    s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), n))
    fresh = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(4), n))
    ps = s.pipeline_state
    s = s.replace(pipeline_state=ps.replace(qpos=ps.qpos.at[0, 2].set(10.0)))
    a = jnp.zeros((n, 4))
    out = jax.tree.map(np.asarray, jax.jit(jax.vmap(env.step_from))(s, a, fresh))
    plain = jax.tree.map(np.asarray, jax.jit(jax.vmap(ENV.step))(s, a))
    assert out.done[0] == 1.0 and np.all(out.done[1:] == 0.0)
    np.testing.assert_array_equal(out.reward, plain.reward)
    np.testing.assert_array_equal(out.obs[0], np.asarray(fresh.obs[0]))
    np.testing.assert_array_equal(
        out.pipeline_state.qpos[0], np.asarray(fresh.pipeline_state.qpos[0])
    )
    np.testing.assert_array_equal(
        out.info["track"].gate_pos[0], np.asarray(fresh.info["track"].gate_pos[0])
    )
    assert out.info["steps"][0] == 0 and out.info["truncation"][0] == 0.0
    # two compiled programs: equal to float reassociation (XLA fuses them apart)
    np.testing.assert_allclose(out.obs[1:], plain.obs[1:], rtol=1e-6, atol=1e-8)
    np.testing.assert_array_equal(out.info["steps"][1:], plain.info["steps"][1:])
