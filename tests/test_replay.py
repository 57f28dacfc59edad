"""The C-engine replay's numpy observation and gate logic against the JAX env, on a
recorded flight (one pass, then a miss), and mj_step against mjx.step on it."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fars_jax.env import Track, make
from fars_jax.env import quadrotor as quad
from fars_jax.env.scenarios import MAX_GATES, PARK_POS
from fars_jax.replay import (
    Flight,
    NpTrack,
    Start,
    action_to_ctrl,
    collision_sites,
    fly,
    gate_crossing,
    observation,
    per_gate_success,
)

ENV = make("easy", "nonfuzzy", miss_ends_episode=1.0)  # the flight ends at its miss
STEPS = 80


def flight_track() -> Track:
    """Gate 0 yawed 0.2 rad on the start line, gate 1 1.6 m further and 0.9 m to the
    side: flying straight passes gate 0 and misses gate 1."""
    pos = np.tile(np.asarray(PARK_POS, np.float32), (MAX_GATES, 1))
    pos[:3] = [(0.0, 0.0, 1.0), (1.6, 0.9, 1.0), (3.2, 0.0, 1.0)]
    yaw = np.zeros(MAX_GATES, np.float32)
    yaw[0] = 0.2
    return Track(
        gate_pos=jnp.asarray(pos),
        gate_yaw=jnp.asarray(yaw),
        num_gates=jnp.asarray(3, jnp.int32),
        gate_radius=jnp.asarray(0.30, jnp.float32),
        goal_pos=jnp.asarray([4.7, 0.0, 1.0], jnp.float32),
        start_pos=jnp.asarray([-1.0, 0.0, 1.0], jnp.float32),
        start_yaw=jnp.asarray(0.0, jnp.float32),
    )


def flight_start(env):
    """The recorded flight's start on `flight_track`: 0.8 m before gate 0 at 3 m/s."""
    quat = jnp.array([np.cos(0.05), 0.0, 0.0, np.sin(0.05)])
    return env.make_state(
        flight_track(),
        jnp.array([-0.8, 0.02, 1.0]),
        quat,
        jnp.array([3.0, 0.1, 0.0]),
        jnp.array([0.05, -0.05, 0.02]),
        jax.random.PRNGKey(0),
    )


@pytest.fixture(scope="module")
def recorded():
    """A JAX flight from `flight_start`, small random actions."""
    s0 = flight_start(ENV)
    actions = jax.random.uniform(
        jax.random.PRNGKey(1), (STEPS, 4), minval=-0.15, maxval=0.15
    )

    def step(s, a):
        s = ENV.step(s, a)
        info = (s.info["gate_index"], s.info["phase"], s.info["prev_action"])
        return s, (s.obs, s.pipeline_state.qpos, s.pipeline_state.qvel, s.metrics,
                   info)  # fmt: skip

    _, out = jax.device_get(jax.jit(lambda s: jax.lax.scan(step, s, actions))(s0))
    return jax.device_get(s0), np.asarray(actions), out


def test_observation_and_gates_match_the_jax_env(recorded):
    s0, _, (obs, qpos, qvel, metrics, (k, phase, prev)) = recorded
    track = NpTrack.from_track(s0.info["track"])
    cfg = ENV.config
    np.testing.assert_allclose(
        observation(
            np.asarray(s0.pipeline_state.qpos, np.float64),
            np.asarray(s0.pipeline_state.qvel, np.float64),
            track,
            0,
            0,
            np.asarray(s0.info["prev_action"]),
            cfg,
        ),
        s0.obs,
        atol=1e-5,
    )
    end = int(np.argmax(metrics["miss"] > 0))
    assert end > 0 and metrics["gates_passed"][end] == 1  # one pass, then the miss
    p_prev = np.asarray(s0.pipeline_state.qpos[:3], np.float64)
    gate_prev = 0
    for t in range(end + 1):
        o = observation(qpos[t], qvel[t], track, int(k[t]), int(phase[t]), prev[t], cfg)
        np.testing.assert_allclose(o, obs[t], atol=1e-5, err_msg=f"step {t}")
        passed, miss = gate_crossing(p_prev, qpos[t, :3], track, gate_prev, 0.02)
        assert passed == (metrics["reward/gate"][t] > 0), t
        assert miss == (metrics["miss"][t] > 0), t
        p_prev, gate_prev = qpos[t, :3], int(k[t])


def test_mj_step_flies_the_recorded_actions_like_mjx(recorded):
    s0, actions, (_, qpos, _, metrics, _) = recorded
    end = int(np.argmax(metrics["miss"] > 0))
    it = iter(actions)
    start = Start.from_state(s0)
    flight = fly(ENV.mj_model, lambda obs: next(it)[None], start, ENV.config, STEPS)
    assert flight.end == "miss" and flight.gates_passed == 1 and not flight.collision
    assert len(flight.qpos) == end + 2  # start + steps up to the miss
    np.testing.assert_allclose(flight.qpos[1:], qpos[: end + 1], atol=2e-4)
    assert per_gate_success([flight], 3) == [1.0, 0.0, 0.0]


@pytest.mark.parametrize("mapping", quad.ACTION_MAPPINGS)
def test_action_to_ctrl_matches_the_env(mapping):
    a = np.linspace(-1.2, 1.2, 25, dtype=np.float32)
    u_h = ENV.config.drone.hover_ctrl
    np.testing.assert_allclose(
        action_to_ctrl(a, u_h, mapping),
        np.asarray(quad.action_to_ctrl(jnp.asarray(a), u_h, mapping)),
        atol=1e-7,
    )


def test_a_crash_names_the_bar_it_touched_and_the_jax_env_agrees():
    """A drone flying straight at gate 0's +y bar (``left``) with the hover command:
    the C flight ends in a collision with ``gate0_left`` (grouped as the active
    gate's left bar), at the step where the JAX env reports its collision."""
    env = make("easy", "nonfuzzy")
    track = flight_track()
    s0 = env.make_state(
        track,
        jnp.array([-0.8, 0.31, 1.0]),  # in line with the bar's inner edge (0.30 m)
        jnp.array([1.0, 0.0, 0.0, 0.0]),
        jnp.array([3.0, 0.0, 0.0]),
        jnp.zeros(3),
        jax.random.PRNGKey(0),
    )
    zeros = np.zeros((1, 4), np.float32)
    flight = fly(env.mj_model, lambda obs: zeros, Start.from_state(s0), env.config, 60)
    assert flight.end == "collision" and flight.collision
    assert flight.hit == "gate0_left" and flight.speed > 2.0
    assert collision_sites([flight]) == {"active gate left": 1}
    assert len(flight.gates) == len(flight.qpos) and flight.gates[-1] == 0

    def step(s, _):
        s = env.step(s, jnp.zeros(4))
        return s, s.metrics["collision"]

    _, collided = jax.jit(lambda s: jax.lax.scan(step, s, None, length=60))(s0)
    assert int(np.argmax(np.asarray(collided) > 0)) == len(flight.qpos) - 2


def test_collision_sites_groups_by_the_gate_flown_at():
    def crashed(gates: int, hit: str):
        return Flight(gates, True, -1, np.zeros((2, 7)), "collision", np.zeros(2),
                      None, hit)  # fmt: skip

    hits = ((2, "gate2_top"), (2, "gate1_right"), (3, "floor"),
            (1, "gate1_bottom+gate1_left"), (0, "gate5_top"))  # fmt: skip
    flights = [crashed(g, hit) for g, hit in hits]
    flights.append(Flight(8, False, 500, np.zeros((2, 7)), "lap", np.zeros(2), None))
    assert collision_sites(flights) == {
        "active gate bottom": 1,
        "active gate left": 1,
        "active gate top": 1,
        "floor": 1,
        "gate 5 top": 1,
        "passed gate right": 1,
    }
