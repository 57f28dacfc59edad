"""`EnvConfig.decimation`: the policy acts every `decimation` physics steps (IsaacLab's
name; 2 is its quadcopter's 50 Hz). A control step must be that many 100 Hz steps
under the held action, a contact on any of them must end it, and MuJoCo's C replay
must fly it the same way.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_replay import flight_start

from fars_jax.env import make
from fars_jax.env.racing import CONTACT_MODELS
from fars_jax.replay import Start, fly

LEVEL = jnp.array([1.0, 0.0, 0.0, 0.0])


def _roll(env, s0, actions):
    """(qpos, qvel, obs, metrics) after each of ``actions`` (done envs not reset)."""

    def step(s, a):
        s = env.step(s, a)
        return s, (s.pipeline_state.qpos, s.pipeline_state.qvel, s.obs, s.metrics)

    return jax.device_get(jax.jit(lambda s: jax.lax.scan(step, s, actions)[1])(s0))


def test_a_control_step_at_decimation_2_is_two_physics_steps_holding_the_action():
    fast = make("easy", "nonfuzzy")
    slow = make("easy", "nonfuzzy", decimation=2)
    assert slow.dt == pytest.approx(2 * fast.dt) == pytest.approx(0.02)
    assert slow.episode_length == 750 and fast.episode_length == 1500
    key = jax.random.PRNGKey(3)
    s_fast, s_slow = jax.jit(fast.reset)(key), jax.jit(slow.reset)(key)
    actions = jax.random.uniform(
        jax.random.PRNGKey(4), (12, 4), minval=-0.2, maxval=0.2
    )
    q_f, v_f, obs_f, m_f = _roll(fast, s_fast, jnp.repeat(actions, 2, axis=0))
    q_s, v_s, obs_s, m_s = _roll(slow, s_slow, actions)
    assert not m_s["collision"].any() and not m_f["collision"].any()
    np.testing.assert_allclose(q_s, q_f[1::2], atol=1e-5)
    np.testing.assert_allclose(v_s, v_f[1::2], atol=1e-4)
    # the distance shaping telescopes (gamma 1): one slow step pays two fast ones
    r_f = m_f["reward/dist"].reshape(-1, 2).sum(1)
    np.testing.assert_allclose(m_s["reward/dist"], r_f, atol=1e-5)
    assert np.abs(m_s["reward/dist"]).max() > 1e-3  # the drone does move
    # the slow env's observation is the fast env's after the same physics
    np.testing.assert_allclose(obs_s, obs_f[1::2], atol=1e-5)


@pytest.mark.parametrize("contacts", CONTACT_MODELS)
def test_a_contact_on_the_first_physics_step_ends_the_control_step(contacts):
    """Touching the floor at the start of a control step and climbing off it within
    the first physics step: the 50 Hz step is a collision, though its last physics
    step starts clear (a judge of the last physics step alone would miss it)."""
    fast = make("easy", "nonfuzzy", contacts=contacts)
    slow = make("easy", "nonfuzzy", contacts=contacts, decimation=2)
    track = jax.jit(fast.reset)(jax.random.PRNGKey(0)).info["track"]
    start = track.start_pos.at[2].set(0.035)  # capsules of radius 0.04: 5 mm deep
    args = (track, start, LEVEL, jnp.array([0.0, 0.0, 3.0]), jnp.zeros(3))
    hover = jnp.full((1, 4), fast.hover_action)
    m_slow = _roll(slow, slow.make_state(*args, jax.random.PRNGKey(1)), hover)[3]
    m_fast = _roll(
        fast, fast.make_state(*args, jax.random.PRNGKey(1)), hover.repeat(2, 0)
    )[3]
    assert m_fast["collision"].tolist() == [1.0, 0.0]  # only the first step touches
    assert m_slow["collision"].tolist() == [1.0]
    assert m_slow["reward/die"][0] < 0 and m_slow["out_of_bounds"][0] == 0


def test_the_c_replay_flies_decimation_2_as_the_env():
    """A recorded 50 Hz JAX flight (a pass, then a miss) flown again by
    `fars_jax.replay.fly` with `mujoco.mj_step` under the same actions."""
    env = make("easy", "nonfuzzy", miss_ends_episode=1.0, decimation=2)
    s0 = flight_start(env)
    actions = np.asarray(
        jax.random.uniform(jax.random.PRNGKey(1), (40, 4), minval=-0.15, maxval=0.15)
    )
    qpos, _, _, metrics = _roll(env, s0, jnp.asarray(actions))
    end = int(np.argmax(metrics["miss"] > 0))
    assert end > 0 and metrics["gates_passed"][end] == 1
    s0 = jax.device_get(s0)
    start = Start.from_state(s0)
    it = iter(actions)
    flight = fly(env.mj_model, lambda obs: next(it)[None], start, env.config, 40)
    assert flight.end == "miss" and flight.gates_passed == 1 and not flight.collision
    assert len(flight.qpos) == end + 2  # start + one row per control step
    np.testing.assert_allclose(flight.qpos[1:], qpos[: end + 1], atol=2e-4)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_a_decimation_that_is_not_a_whole_number_above_0_is_refused(bad):
    with pytest.raises(ValueError, match="decimation must be a whole number >= 1"):
        make("easy", decimation=bad)
