"""Race videos rendered with MuJoCo's own renderer (``mujoco.Renderer``).

``fars-eval DIR --video N [--video-from F] [--camera chase|top|side] [--out
FILE.mp4|.gif]`` renders N episodes, from episode F on (default 0), of the evaluation
that ``fars-eval DIR --episodes E --seed S`` scores (the same keys, so the same tracks
and starts; a clip's episode index, in FILE.json, is its episode in that evaluation),
with the gates coloured as in the paper's Fig. 4 (passed
green, active yellow, pending red) and an overlay: run, episode, time, speed, gates.

Offscreen rendering needs a headless OpenGL: ``MUJOCO_GL=egl`` (NVIDIA, or Mesa's
software EGL on a CPU machine) or ``osmesa``, chosen when ``mujoco`` is first imported;
``fars_jax/__init__.py`` picks one when unset (docs/export.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from fars_jax.env.scenarios import MAX_GATES
from fars_jax.options import CAMERAS
from fars_jax.replay import NpTrack

GATE_PASSED = (0.1, 0.85, 0.2, 1.0)
GATE_ACTIVE = (1.0, 0.85, 0.0, 1.0)
GATE_PENDING = (0.9, 0.1, 0.1, 1.0)
VIDEO_FORMATS = (".mp4", ".gif")
TRAIL_POINTS = 60  # past positions drawn as a line behind the drone


class RenderError(ValueError):
    """Rendering cannot run here (no OpenGL) or was asked something invalid."""


@dataclasses.dataclass(frozen=True)
class Episode:
    """One flown episode, ready to render.

    Attributes:
        qpos: drone free joint per step, start included.       (T + 1, 7)
        gates_passed: gates passed so far, per step.            (T + 1,)
        track: the track.
        dt: seconds per step.
        label: first overlay line (run, episode).
        collision, lap_steps: the episode's outcome as fars-eval scores it.
    """

    qpos: np.ndarray
    gates_passed: np.ndarray
    track: NpTrack
    dt: float
    label: str = ""
    collision: bool = False
    lap_steps: int = -1


def gate_rgba(num_gates: int, gates_passed: int) -> np.ndarray:
    """(MAX_GATES, 4) colours: passed green, active yellow, pending red (unused
    gates, parked below the floor, get the pending colour)."""
    idx = np.arange(MAX_GATES)
    out = np.empty((MAX_GATES, 4))
    out[:] = GATE_PENDING
    out[idx < gates_passed] = GATE_PASSED
    if gates_passed < num_gates:
        out[gates_passed] = GATE_ACTIVE
    return out


def _track_box(track: NpTrack, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), extent (3,)) of the gates in use, the goal and the flight."""
    pts = np.concatenate(
        [track.gate_pos[: track.num_gates], track.goal_pos[None], qpos[:, :3]]
    )
    lo, hi = pts.min(0), pts.max(0)
    return 0.5 * (lo + hi), hi - lo


def camera_poses(
    kind: str, episode: Episode, fovy_deg: float = 45.0, aspect: float = 16 / 9
) -> np.ndarray:
    """Free-camera pose per step: (T + 1, 6) = lookat (3), distance, azimuth,
    elevation (deg), for ``kind`` in CAMERAS.

    chase: 1.6 m behind the drone along its (smoothed) heading, looking down 20 deg;
    top: straight down on the track; side: from -y, 15 deg down, the whole track.
    """
    if kind not in CAMERAS:
        raise RenderError(f"unknown camera {kind!r}; valid: {', '.join(CAMERAS)}")
    q = episode.qpos
    n = len(q)
    if kind == "chase":
        w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
        yaw = np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        # Exponential smoothing (about 0.3 s) so the camera does not shake.
        alpha = min(1.0, episode.dt / 0.3)
        smooth = np.empty_like(yaw)
        acc = yaw[0]
        for i, v in enumerate(yaw):
            acc += alpha * (v - acc)
            smooth[i] = acc
        return np.column_stack(
            [q[:, :3], np.full(n, 1.6), np.degrees(smooth), np.full(n, -20.0)]
        )
    centre, extent = _track_box(episode.track, q)
    half_fov = math.radians(fovy_deg) / 2
    if kind == "top":
        # azimuth 90: +x to the right of the image, +y up
        span = max(extent[0] / aspect, extent[1]) * 0.5 + 0.8
        dist = span / math.tan(half_fov)
        pose = [*centre[:2], 0.0, dist, 90.0, -89.9]
    else:
        span = max(extent[0] / aspect, extent[2]) * 0.5 + 0.5
        dist = span / math.tan(half_fov) + extent[1] * 0.5
        pose = [*centre, dist, 90.0, -25.0]
    return np.tile(np.asarray(pose, np.float64), (n, 1))


def overlay(frame: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """Draw ``lines`` of text top left on a dark box; (H, W, 3) uint8 -> same."""
    from PIL import Image, ImageDraw, ImageFont

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    size = max(10, frame.shape[0] // 24)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: one bitmap size
        font = ImageFont.load_default()
    boxes = [draw.textbbox((0, 0), t, font=font) for t in lines]
    width = max(b[2] for b in boxes) + 12
    height = sum(b[3] - b[1] + 4 for b in boxes) + 10
    draw.rectangle([4, 4, 4 + width, 4 + height], fill=(0, 0, 0, 150))
    y = 9
    for text, box in zip(lines, boxes, strict=True):
        draw.text((10, y - box[1]), text, font=font, fill=(255, 255, 255, 255))
        y += box[3] - box[1] + 4
    return np.asarray(img)


def _gate_geoms(model: mujoco.MjModel) -> np.ndarray:
    """(MAX_GATES, 4) geom ids of each gate's bars."""
    name = mujoco.mjtObj.mjOBJ_GEOM
    return np.array(
        [
            [
                mujoco.mj_name2id(model, name, f"gate{g}_{s}")
                for s in ("top", "bottom", "left", "right")
            ]
            for g in range(MAX_GATES)
        ]
    )


def make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """``mujoco.Renderer`` with an offscreen buffer of at least width x height.

    Raises:
        RenderError: no headless OpenGL could be created (the message says how to
            get one).
    """
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as err:  # GL back ends raise many types
        gl = os.environ.get("MUJOCO_GL", "(unset: glfw, needs a display)")
        raise RenderError(
            f"cannot create an OpenGL context for rendering (MUJOCO_GL={gl}): "
            f"{type(err).__name__}: {err}. Set MUJOCO_GL=egl or MUJOCO_GL=osmesa "
            "before Python starts; on Debian/Ubuntu `apt-get install libegl1 "
            "libegl-mesa0 libgl1-mesa-dri` (egl) or `libosmesa6` (osmesa)"
        ) from err


def render_episode(
    model: mujoco.MjModel,
    episode: Episode,
    camera: str = "chase",
    width: int = 640,
    height: int = 360,
    stride: int = 4,
    renderer: mujoco.Renderer | None = None,
    shadows: bool = False,
) -> Iterator[np.ndarray]:
    """Frames (height, width, 3) uint8 of every ``stride``-th step of ``episode``.

    ``model`` (``env.mj_model`` of the racing env, so the same XML and gate size) is
    copied: gate colours are set on the copy. A given ``renderer`` (built by
    ``make_renderer`` on such a copy, reused across episodes) brings its own model.
    Shadows and reflections are off by default (5x faster on Mesa's software
    renderer).
    """
    own = renderer is None
    r = make_renderer(_copy(model), width, height) if own else renderer
    model = r.model
    try:
        data = mujoco.MjData(model)
        track = episode.track
        data.mocap_pos[:] = track.gate_pos
        data.mocap_quat[:] = track.gate_quat
        geoms = _gate_geoms(model)
        poses = camera_poses(
            camera, episode, float(model.vis.global_.fovy), width / height
        )
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        steps = list(range(0, len(episode.qpos), stride))
        if steps[-1] != len(episode.qpos) - 1:  # always show the last state
            steps.append(len(episode.qpos) - 1)
        for t in steps:
            data.qpos[:] = episode.qpos[t]
            mujoco.mj_kinematics(model, data)
            model.geom_rgba[geoms.reshape(-1)] = np.repeat(
                gate_rgba(track.num_gates, int(episode.gates_passed[t])), 4, axis=0
            )
            cam.lookat[:] = poses[t, :3]
            cam.distance, cam.azimuth, cam.elevation = poses[t, 3:]
            r.update_scene(data, camera=cam)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = shadows
            _add_trail(r.scene, episode.qpos[max(0, t - TRAIL_POINTS * 2) : t + 1 : 2])
            frame = r.render()
            speed = _speed(episode, t)
            yield overlay(
                frame,
                [
                    episode.label,
                    f"t {t * episode.dt:5.2f} s   {speed:4.1f} m/s   gates "
                    f"{int(episode.gates_passed[t])}/{track.num_gates}",
                ],
            )
    finally:
        if own:
            r.close()


def _copy(model: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.copy(model)


def _speed(episode: Episode, t: int) -> float:
    """Speed at step t from the positions (central difference), m/s."""
    q = episode.qpos
    a, b = max(t - 1, 0), min(t + 1, len(q) - 1)
    return float(np.linalg.norm(q[b, :3] - q[a, :3]) / max((b - a) * episode.dt, 1e-9))


def _add_trail(scene: mujoco.MjvScene, qpos: np.ndarray) -> None:
    """Append the flown path (line segments through qpos[:, :3]) to the scene."""
    for a, b in zip(qpos[:-1, :3], qpos[1:, :3], strict=True):
        if scene.ngeom >= scene.maxgeom:
            return
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(
            g,
            mujoco.mjtGeom.mjGEOM_LINE,
            np.zeros(3),
            np.zeros(3),
            np.zeros(9),
            np.array([0.1, 0.3, 1.0, 1.0], np.float32),
        )
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, 3.0, a, b)
        scene.ngeom += 1


# ---------------------------------------------------------------- evaluation episodes
def record_eval_episodes(
    trainer: Any, state: Any, eval_episodes: int, seed: int, count: int, start: int = 0
) -> list[dict[str, np.ndarray]]:
    """Fly ``count`` of ``fars-eval``'s ``eval_episodes`` episodes for ``seed``, from
    episode ``start`` on (its keys, ``split(PRNGKey(seed), eval_episodes)``; its
    deterministic policy; its end of an episode: done or the lap complete) with the
    JAX env.

    Returns per episode: ``qpos`` (T + 1, 7), ``gates_passed`` (T + 1,), ``track``
    (NpTrack), ``collision`` (bool), ``lap_steps`` (int, -1 if no lap).
    """
    import jax
    import jax.numpy as jnp

    env = trainer.env_for(state)
    policy = trainer.policy(state, deterministic=True)
    keys = jax.random.split(jax.random.PRNGKey(seed), eval_episodes)
    keys = keys[start : start + count]

    def run(keys):
        s0 = jax.vmap(env.reset)(keys)
        num_gates = s0.info["track"].num_gates

        def step(carry, _):
            s, alive = carry
            action, _ = policy(s.obs, jax.random.PRNGKey(0))
            s = jax.vmap(env.step)(s, action)
            gates = s.metrics["gates_passed"].astype(jnp.int32)
            ended = (s.done > 0) | (gates >= num_gates)
            out = (s.pipeline_state.qpos, gates, alive, s.metrics["collision"] > 0)
            return (s, alive & ~ended), out

        _, (qpos, gates, alive, collision) = jax.lax.scan(
            step, (s0, jnp.ones(keys.shape[0], bool)), None, length=env.episode_length
        )
        return s0.info["track"], s0.pipeline_state.qpos, qpos, gates, alive, collision

    track, q0, qpos, gates, alive, collision = jax.device_get(jax.jit(run)(keys))
    out = []
    num_gates = int(np.asarray(track.num_gates)[0])
    for i in range(len(q0)):
        steps = int(alive[:, i].sum())  # steps flown, the one that ends it included
        g = np.concatenate([[0], gates[:steps, i]])
        lap = np.nonzero(g >= num_gates)[0]
        out.append(
            {
                "qpos": np.concatenate([q0[i][None], qpos[:steps, i]]).astype(
                    np.float64
                ),
                "gates_passed": g,
                "track": NpTrack.from_track(track, i),
                "collision": bool(collision[steps - 1, i]),
                "lap_steps": int(lap[0]) if lap.size else -1,
            }
        )
    return out


def write_video(frames: Iterator[np.ndarray], path: Path, fps: float) -> int:
    """Write frames to ``path`` (.mp4 through imageio-ffmpeg, .gif through Pillow);
    returns the number of frames."""
    try:
        import imageio.v2 as imageio
    except ImportError as err:
        raise RenderError(
            "writing videos needs imageio and imageio-ffmpeg: pip install "
            "'fars-jax[video]'"
        ) from err
    n = 0
    if path.suffix == ".gif":
        # Pillow's GIF writer wants every frame at once; GIFs are short
        frames = list(frames)
        imageio.mimsave(path, frames, format="GIF", duration=1000.0 / fps, loop=0)
        return len(frames)
    with imageio.get_writer(
        path,
        format="FFMPEG",
        fps=fps,
        codec="libx264",
        quality=7,
        macro_block_size=2,
        ffmpeg_log_level="error",
    ) as w:
        for f in frames:
            w.append_data(f)
            n += 1
    return n


def _gate_model(loaded: Any, indices: Sequence[int]) -> mujoco.MjModel:
    """The C model whose gates are those of the runs rendered (a scenario sweep's
    runs may fly other gates than the folder's model).

    Raises:
        fars_jax.export.ExportError: the runs fly gates of different sizes.
    """
    from fars_jax.env.quadrotor import build_model
    from fars_jax.env.scenarios import get_scenario
    from fars_jax.export import ExportError
    from fars_jax.ppo.run import run_scenario

    env = loaded.trainer.env
    spec = loaded.spec
    names = dict.fromkeys(run_scenario(spec, spec.runs[i]) for i in indices)
    sizes = {get_scenario(n).gate_diameter for n in names}
    if len(sizes) > 1:
        raise ExportError(
            f"the runs fly gates of different sizes ({', '.join(names)}); render one "
            "scenario's runs at a time with --run"
        )
    (size,) = sizes
    if size == env.scenario.gate_diameter:
        return env.mj_model
    return build_model(size, env.config.drone)


def eval_video(
    run_dir: Path,
    videos: int,
    out: Path | None = None,
    camera: str = "chase",
    run: int | None = None,
    episodes: int = 5000,
    seed: int = 1_000_003,
    iteration: int | None = None,
    width: int | None = None,
    height: int | None = None,
    start: int = 0,
    weights: str | None = None,
) -> tuple[Path, list[dict[str, Any]]]:
    """Render ``videos`` of fars-eval's episodes of each run (or ``run``), from
    episode ``start`` on, into one video, and beside it FILE.json saying which (run,
    episode, outcome); returns (path, those rows). ``weights``: the policies' last
    weights or their average (`fars_jax.ppo.run.resolve_weights`; None: the
    folder's trained policy, as fars-eval's).

    Raises:
        fars_jax.export.ExportError (a ValueError): bad folder, run or path.
        RenderError: bad camera or format, or no OpenGL.
    """
    from fars_jax.export import ExportError, select_loaded_run

    out = out or run_dir / "eval_video.mp4"
    check_video_args(out, camera)
    if not 1 <= videos <= episodes:
        raise ExportError(
            f"--video {videos} must be in 1..--episodes ({episodes}): the videos are "
            "episodes of that evaluation"
        )
    if not 0 <= start <= episodes - videos:
        raise ExportError(
            f"--video-from {start} with --video {videos} must be in "
            f"0..{episodes - videos}: the episodes {start}..{start + videos - 1} "
            f"must be among the evaluation's {episodes} (--episodes)"
        )
    loaded, _ = select_loaded_run(
        run_dir, 0 if run is None else run, iteration, weights
    )
    from fars_jax.ppo.checkpoint import select_run

    indices = range(len(loaded.spec.runs)) if run is None else [run]
    env = loaded.trainer.env
    rows, clips = [], []
    for i in indices:
        r = loaded.spec.runs[i]
        state = select_run(loaded.states, i)
        for e, rec in enumerate(
            record_eval_episodes(loaded.trainer, state, episodes, seed, videos, start),
            start=start,
        ):
            label = (
                f"run {i} {r['reward']}/seed{r['seed']}  episode {e} (eval seed {seed})"
            )
            clips.append(
                Episode(
                    rec["qpos"],
                    rec["gates_passed"],
                    rec["track"],
                    env.dt,
                    label,
                    rec["collision"],
                    rec["lap_steps"],
                )
            )
            rows.append(
                {
                    "run": i,
                    **r,
                    "episode": e,
                    "gates_passed": int(rec["gates_passed"][-1]),
                    "collision": rec["collision"],
                    "lap_steps": rec["lap_steps"],
                }
            )
    info = {
        "dir": str(run_dir),
        "iteration": loaded.iteration,
        "episodes": episodes,
        "seed": seed,
        "camera": camera,
        "clips": rows,
    }
    write_clips(_gate_model(loaded, indices), clips, out, camera, info, width, height)
    return out, rows


def check_video_args(out: Path, camera: str) -> None:
    """Raise (before anything is flown or written) when ``out`` is not a writable
    .mp4/.gif path or ``camera`` is unknown.

    Raises:
        RenderError: bad format or camera; fars_jax.export.ExportError: ``out``
            cannot be written.
    """
    from fars_jax.export import check_writable

    if out.suffix not in VIDEO_FORMATS:
        raise RenderError(f"--out {out}: a video must end in .mp4 or .gif")
    if camera not in CAMERAS:
        raise RenderError(f"unknown camera {camera!r}; valid: {', '.join(CAMERAS)}")
    check_writable(out)


def write_clips(
    model: mujoco.MjModel,
    clips: Sequence[Episode],
    out: Path,
    camera: str,
    info: dict[str, Any],
    width: int | None = None,
    height: int | None = None,
) -> Path:
    """Render ``clips`` one after the other into ``out`` in real time, and ``info``
    (what the clips are) beside it as FILE.json; returns ``out``.

    The video is written under a temporary name and renamed, so a failed render
    leaves nothing. Default size: 480 x 270 for a GIF, 640 x 360 for an MP4.
    """
    gif = out.suffix == ".gif"
    width = width or (480 if gif else 640)
    height = height or (270 if gif else 360)
    dt = clips[0].dt
    fps = 20.0 if gif else 25.0
    stride = max(1, round(1.0 / (fps * dt)))  # real time
    renderer = make_renderer(_copy(model), width, height)

    def frames():
        for clip in clips:
            yield from render_episode(
                model, clip, camera, width, height, stride, renderer=renderer
            )

    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    try:
        write_video(frames(), tmp, 1.0 / (stride * dt))
        os.replace(tmp, out)
    finally:
        renderer.close()
        tmp.unlink(missing_ok=True)
    out.with_suffix(".json").write_text(json.dumps(info, indent=2) + "\n")
    return out
