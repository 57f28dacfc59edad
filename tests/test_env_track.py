"""Procedural zigzag tracks: every rule of issue 3 on 1000 tracks per scenario."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from fars_jax.env import SCENARIOS, Scenario, sample_track
from fars_jax.env.scenarios import ARENA_HIGH, ARENA_LOW, MAX_GATES, PARK_POS

N_TRACKS = 1000
TOL = 1e-5


@pytest.fixture(scope="module", params=list(SCENARIOS))
def tracks(request):
    name = request.param
    keys = jax.random.split(jax.random.PRNGKey(42), N_TRACKS)
    tr = jax.jit(jax.vmap(lambda k: sample_track(k, name)))(keys)
    return SCENARIOS[name], jax.tree.map(np.asarray, tr)


def _is_choice(values: np.ndarray, choices) -> np.ndarray:
    return np.min(np.abs(values[..., None] - np.asarray(choices)), axis=-1) < TOL


def test_scenario_parameters():
    assert tuple(SCENARIOS) == ("easy", "medium", "hard")
    e, m, h = SCENARIOS["easy"], SCENARIOS["medium"], SCENARIOS["hard"]
    assert (e.num_gates, m.num_gates, h.num_gates) == (6, 8, 8)
    assert (e.gate_diameter, m.gate_diameter, h.gate_diameter) == (0.60, 0.60, 0.45)
    assert e.spacing_choices == (1.5, 1.75, 2.0)
    assert m.spacing_choices == h.spacing_choices == (1.0, 1.25, 1.5)
    assert e.height_choices == (1.0,)
    assert m.height_choices == h.height_choices == (0.5, 1.0, 1.5, 2.0)
    assert (e.yaw_max_deg, m.yaw_max_deg, h.yaw_max_deg) == (10.0, 10.0, 60.0)
    assert isinstance(e, Scenario)
    assert MAX_GATES == 8


def test_shapes_and_counts(tracks):
    sc, tr = tracks
    assert tr.gate_pos.shape == (N_TRACKS, MAX_GATES, 3)
    assert tr.gate_yaw.shape == (N_TRACKS, MAX_GATES)
    assert np.all(tr.num_gates == sc.num_gates)
    np.testing.assert_allclose(tr.gate_radius, sc.gate_diameter / 2)
    for leaf in jax.tree.leaves(tr):
        assert np.all(np.isfinite(leaf))


def test_gates_along_x_with_scenario_spacing(tracks):
    sc, tr = tracks
    n = sc.num_gates
    x = tr.gate_pos[:, :n, 0]
    np.testing.assert_allclose(x[:, 0], 0.0)
    assert np.all(_is_choice(np.diff(x, axis=1), sc.spacing_choices))
    # every choice is drawn
    gaps = np.round(np.diff(x, axis=1), 4)
    assert set(np.unique(gaps)) == set(np.round(sc.spacing_choices, 4))


def test_zigzag_lateral_offsets(tracks):
    sc, tr = tracks
    n = sc.num_gates
    y = tr.gate_pos[:, :n, 1]
    np.testing.assert_array_equal(y[:, 0], 0.0)
    np.testing.assert_array_equal(y[:, n - 1], 0.0)
    inner = y[:, 1 : n - 1]
    assert np.all(inner != 0.0)
    # strict alternation of sides
    assert np.all(np.sign(inner[:, 1:]) == -np.sign(inner[:, :-1]))
    # both starting sides occur
    assert 0.3 < np.mean(inner[:, 0] > 0) < 0.7
    # |y| = choice + U(-0.1, 0.1)
    mag = np.abs(inner)
    dev = np.min(np.abs(mag[..., None] - np.asarray(sc.lateral_choices)), axis=-1)
    assert np.all(dev <= sc.lateral_jitter + TOL)
    assert dev.max() > 0.8 * sc.lateral_jitter  # the perturbation is really drawn
    assert mag.min() >= min(sc.lateral_choices) - sc.lateral_jitter - TOL
    assert mag.max() <= max(sc.lateral_choices) + sc.lateral_jitter + TOL


def test_heights_and_yaw(tracks):
    sc, tr = tracks
    n = sc.num_gates
    assert np.all(_is_choice(tr.gate_pos[:, :n, 2], sc.height_choices))
    assert set(np.unique(np.round(tr.gate_pos[:, :n, 2], 4))) == set(
        np.round(sc.height_choices, 4)
    )
    yaw = np.rad2deg(tr.gate_yaw[:, :n])
    assert np.all(np.abs(yaw) <= sc.yaw_max_deg + 1e-4)
    assert np.abs(yaw).max() > 0.9 * sc.yaw_max_deg
    # normal from yaw: (cos, sin, 0)
    nrm = np.asarray(jax.vmap(lambda t: t.gate_normal)(tr))
    np.testing.assert_allclose(nrm[..., 0], np.cos(tr.gate_yaw), atol=1e-6)
    np.testing.assert_allclose(nrm[..., 1], np.sin(tr.gate_yaw), atol=1e-6)


def test_unused_gates_parked(tracks):
    sc, tr = tracks
    parked = tr.gate_pos[:, sc.num_gates :]
    np.testing.assert_allclose(parked, np.broadcast_to(PARK_POS, parked.shape))
    assert np.all(parked[..., 2] < 0)  # below the floor, unreachable


def test_start_goal_and_arena(tracks):
    sc, tr = tracks
    n = sc.num_gates
    g0, gl = tr.gate_pos[:, 0], tr.gate_pos[:, n - 1]
    n0 = np.stack([np.cos(tr.gate_yaw[:, 0]), np.sin(tr.gate_yaw[:, 0])], -1)
    nl = np.stack([np.cos(tr.gate_yaw[:, n - 1]), np.sin(tr.gate_yaw[:, n - 1])], -1)
    rel = tr.start_pos - g0
    along = np.sum(rel[:, :2] * n0, axis=-1)
    assert np.all(along <= -sc.start_distance[0] + TOL)
    assert np.all(along >= -sc.start_distance[1] - TOL)
    np.testing.assert_allclose(rel[:, 2], 0.0, atol=TOL)  # at gate height
    np.testing.assert_allclose(tr.start_yaw, tr.gate_yaw[:, 0])  # facing gate 0
    grel = tr.goal_pos - gl
    np.testing.assert_allclose(
        np.sum(grel[:, :2] * nl, axis=-1), sc.goal_distance, atol=TOL
    )
    np.testing.assert_allclose(grel[:, 2], 0.0, atol=TOL)
    low, high = np.asarray(ARENA_LOW), np.asarray(ARENA_HIGH)
    margin = 0.5  # start perturbations and the gate frames stay inside too
    for pts in (tr.start_pos, tr.goal_pos, *np.moveaxis(tr.gate_pos[:, :n], 1, 0)):
        assert np.all(pts >= low + np.array([margin, margin, 0.2]))
        assert np.all(pts <= high - margin)


def test_deterministic_and_varied():
    k = jax.random.PRNGKey(3)
    a, b = sample_track(k, "medium"), sample_track(k, "medium")
    np.testing.assert_array_equal(a.gate_pos, b.gate_pos)
    c = sample_track(jax.random.PRNGKey(4), "medium")
    assert not np.allclose(a.gate_pos, c.gate_pos)


def test_unknown_scenario_raises():
    with pytest.raises(ValueError, match="easy.*medium.*hard"):
        sample_track(jax.random.PRNGKey(0), "extreme")
