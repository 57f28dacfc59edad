"""Rendering with mujoco.Renderer: a scripted flight's frames, gate colours, cameras.

Needs an offscreen OpenGL (MUJOCO_GL=egl or osmesa; `make test` finds or installs
one, tests/setup_render.sh).
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from fars_jax.env import make, sample_track
from fars_jax.render import (
    CAMERAS,
    GATE_ACTIVE,
    GATE_PASSED,
    GATE_PENDING,
    Episode,
    RenderError,
    camera_poses,
    gate_rgba,
    render_episode,
    write_video,
)
from fars_jax.replay import NpTrack

ENV = make("easy", "nonfuzzy")
W, H = 320, 180


def scripted_episode(steps: int = 190) -> Episode:
    """A straight-line flight through every gate centre to the goal; gates_passed
    counts the centres behind the drone."""
    track = NpTrack.from_track(sample_track(jax.random.PRNGKey(1), "easy"))
    n = track.num_gates
    pts = np.concatenate(
        [track.gate_pos[:1] - [1.5, 0, 0], track.gate_pos[:n], track.goal_pos[None]]
    )
    s = np.linspace(0, len(pts) - 1, steps + 1)
    pos = np.stack([np.interp(s, np.arange(len(pts)), pts[:, j]) for j in range(3)], 1)
    qpos = np.concatenate([pos, np.tile([1.0, 0, 0, 0], (steps + 1, 1))], 1)
    gates = np.clip(np.floor(s).astype(int), 0, n)
    return Episode(qpos, gates, track, ENV.dt, "scripted")


def colour_mask(frame: np.ndarray, kind: str) -> np.ndarray:
    """Pixels of a gate colour under MuJoCo's lighting: the hue, not the value."""
    r, g, b = (frame[..., i].astype(float) for i in range(3))
    if kind == "green":
        return (g > 60) & (r < 0.5 * g) & (b < 0.5 * g)
    if kind == "yellow":
        return (r > 60) & (g > 0.6 * r) & (b < 0.3 * np.minimum(r, g))
    return (r > 60) & (g < 0.35 * r) & (b < 0.35 * r)  # red


def test_twenty_frames_of_a_scripted_flight_show_the_gate_colours():
    ep = scripted_episode()
    frames = list(render_episode(ENV.mj_model, ep, "top", W, H, stride=10))
    assert len(frames) == 20
    for f in frames:
        assert f.shape == (H, W, 3) and f.dtype == np.uint8
    for a, b in zip(frames, frames[1:], strict=False):
        assert np.mean(np.any(a != b, axis=-1)) > 1e-4  # the drone and trail move
    count = {
        k: [int(colour_mask(f, k).sum()) for f in frames]
        for k in ("green", "yellow", "red")
    }
    # start: gate 0 active, the rest pending; mid-flight all three; end: all passed
    assert count["green"][0] == 0 and count["yellow"][0] > 0 and count["red"][0] > 0
    mid = 10
    assert min(count["green"][mid], count["yellow"][mid], count["red"][mid]) > 0
    assert count["green"][-1] > 0 and count["yellow"][-1] == 0
    assert count["red"][-1] == 0


@pytest.mark.parametrize("camera", ["chase", "side"])
def test_other_cameras_render_and_follow(camera):
    ep = scripted_episode(40)
    frames = list(render_episode(ENV.mj_model, ep, camera, W, H, stride=20))
    assert len(frames) == 3 and frames[0].shape == (H, W, 3)
    assert not np.array_equal(frames[0], frames[-1])


def test_gate_colours_and_camera_poses():
    rgba = gate_rgba(6, 2)
    assert rgba.shape == (8, 4)
    assert tuple(rgba[0]) == tuple(rgba[1]) == GATE_PASSED
    assert tuple(rgba[2]) == GATE_ACTIVE
    assert all(tuple(c) == GATE_PENDING for c in rgba[3:])
    assert tuple(gate_rgba(6, 6)[5]) == GATE_PASSED  # a lap: nothing active
    ep = scripted_episode(30)
    for camera in CAMERAS:
        poses = camera_poses(camera, ep)
        assert poses.shape == (31, 6) and np.all(np.isfinite(poses))
    chase = camera_poses("chase", ep)
    np.testing.assert_allclose(chase[:, :3], ep.qpos[:, :3])  # it follows the drone
    with pytest.raises(RenderError, match="valid: chase, top, side"):
        camera_poses("front", ep)


def test_mp4_and_gif_are_written(tmp_path):
    import imageio.v3 as iio

    ep = scripted_episode(20)
    frames = list(render_episode(ENV.mj_model, ep, "top", W, H, stride=5))
    for name in ("a.mp4", "a.gif"):
        n = write_video(iter(frames), tmp_path / name, fps=20)
        assert n == len(frames) == 5
        back = iio.imread(tmp_path / name)
        assert back.shape[0] == 5 and back.shape[1:3] == (H, W)
