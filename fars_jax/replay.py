"""Fly an exported policy in MuJoCo's C engine (``mujoco.mj_step``), outside JAX.

``python -m fars_jax.replay FILE.onnx|FILE.npz [--scenario hard] [--episodes N]
[--seed S]`` flies the policy on the tracks and start states that ``fars-eval`` uses
for the same ``--episodes``/``--seed`` (drawn with the package's ``env.reset``), with
the observation and gate logic of ``fars_jax.env.racing`` re-written in numpy on the C
state (tested against the JAX env on recorded flights), and prints the per-gate
success as ``fars-eval`` reports it. This is the check that a policy trained in MJX
flies in the reference engine. ``--against DIR/eval.json`` takes the tracks of that
evaluation (its seed and episodes) and prints its per-gate success and the difference
beside the replay's (the policy's metadata names its run). ``--video N [--out
FILE.mp4|.gif] [--camera chase|top|side]`` renders the first N C-engine flights with
``fars_jax.render`` (fars-eval --video's colours and overlay): a video of an exported
policy, made without its checkpoint or JAX training state.

An episode ends as in ``fars-eval``: at a contact (gate frame or floor), a missed gate
(where ``miss_ends_episode``),
leaving the arena, a non-finite state, the time limit, or once the last gate is passed.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from fars_jax.env.racing import HOVER, RACING, EnvConfig
from fars_jax.env.scenarios import ARENA_HIGH, ARENA_LOW
from fars_jax.options import CAMERAS


@dataclasses.dataclass(frozen=True)
class NpTrack:
    """A ``fars_jax.env.track.Track`` as numpy (one track, unbatched)."""

    gate_pos: np.ndarray  # (G, 3) gate centres, m
    gate_yaw: np.ndarray  # (G,) rad
    num_gates: int
    gate_radius: float  # half side of the opening, m
    goal_pos: np.ndarray  # (3,)

    @property
    def gate_normal(self) -> np.ndarray:
        """(G, 3) unit normals (cos yaw, sin yaw, 0)."""
        c, s = np.cos(self.gate_yaw), np.sin(self.gate_yaw)
        return np.stack([c, s, np.zeros_like(c)], axis=-1)

    @property
    def gate_quat(self) -> np.ndarray:
        """(G, 4) MuJoCo quaternions (w, x, y, z)."""
        h = 0.5 * self.gate_yaw
        z = np.zeros_like(h)
        return np.stack([np.cos(h), z, z, np.sin(h)], axis=-1)

    @classmethod
    def from_track(cls, track: Any, index: int | None = None) -> NpTrack:
        """From a (batched, then ``index`` picks one) JAX Track."""
        pick = (
            (lambda x: np.asarray(x))
            if index is None
            else (lambda x: np.asarray(x)[index])
        )
        return cls(
            gate_pos=pick(track.gate_pos).astype(np.float64),
            gate_yaw=pick(track.gate_yaw).astype(np.float64),
            num_gates=int(pick(track.num_gates)),
            gate_radius=float(pick(track.gate_radius)),
            goal_pos=pick(track.goal_pos).astype(np.float64),
        )


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) -> body-to-world rotation (3, 3)."""
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def target(track: NpTrack, gate_index: int, phase: int) -> tuple[np.ndarray, ...]:
    """Active target (position (3,), normal (3,)): gate ``gate_index``, or the goal
    with the last gate's normal when hovering."""
    last = track.num_gates - 1
    k = min(max(gate_index, 0), last)
    if phase == HOVER:
        return track.goal_pos, track.gate_normal[last]
    return track.gate_pos[k], track.gate_normal[k]


def observation(
    qpos: np.ndarray,
    qvel: np.ndarray,
    track: NpTrack,
    gate_index: int,
    phase: int,
    prev_action: np.ndarray,
    cfg: EnvConfig,
) -> np.ndarray:
    """The env's observation (``OBS_LAYOUT``, 33 floats) from the C state.

    Args:
        qpos: (7,) free joint: world position, quaternion. qvel: (6,) world linear
            velocity, body angular velocity. prev_action: (4,) last applied action.
    """
    p = qpos[:3]
    R = quat_to_mat(qpos[3:7])
    Rt = R.T
    tgt, nrm = target(track, gate_index, phase)
    last = track.num_gates - 1
    if gate_index + 1 < track.num_gates and phase == RACING:
        nxt, nxt_n = target(track, gate_index + 1, phase)
    else:
        nxt, nxt_n = track.goal_pos, track.gate_normal[last]
    obs = np.concatenate(
        [
            Rt @ (tgt - p) / cfg.pos_scale,
            Rt @ nrm,
            Rt @ (nxt - p) / cfg.pos_scale,
            Rt @ nxt_n,
            Rt @ qvel[:3] / cfg.vel_scale,
            R.reshape(-1),
            qvel[3:6] / cfg.angvel_scale,
            prev_action,
            [float(phase)],
            p[2:3] / cfg.pos_scale,
        ]
    )
    obs = np.nan_to_num(obs, nan=0.0, posinf=cfg.obs_clip, neginf=-cfg.obs_clip)
    return np.clip(obs, -cfg.obs_clip, cfg.obs_clip).astype(np.float32)


def gate_crossing(
    p_prev: np.ndarray,
    p: np.ndarray,
    track: NpTrack,
    gate_index: int,
    pass_margin: float,
) -> tuple[bool, bool]:
    """(passed, missed) the active gate on the segment p_prev -> p (racing phase).

    A forward crossing of the gate plane inside the opening shrunk by ``pass_margin``
    passes; one outside it misses (docs/env.md).
    """
    k = min(max(gate_index, 0), track.num_gates - 1)
    g, yaw = track.gate_pos[k], track.gate_yaw[k]
    n = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    lateral = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    s_prev, s_now = float(np.dot(p_prev - g, n)), float(np.dot(p - g, n))
    if not (s_prev < 0.0 <= s_now):
        return False, False
    t = s_prev / (s_prev - s_now)
    cross = p_prev + t * (p - p_prev)
    half = track.gate_radius - pass_margin
    inside = abs(np.dot(cross - g, lateral)) <= half and abs(cross[2] - g[2]) <= half
    return bool(inside), not inside


def action_to_ctrl(action: np.ndarray, hover_ctrl: float, mapping: str) -> np.ndarray:
    """numpy ``fars_jax.env.quadrotor.action_to_ctrl``: [-1, 1] -> motor command."""
    a = np.clip(action, -1.0, 1.0)
    if mapping == "hover":
        return np.where(a < 0, hover_ctrl * (1 + a), hover_ctrl + a * (1 - hover_ctrl))
    return 0.5 * (a + 1.0)


@dataclasses.dataclass(frozen=True)
class Start:
    """An episode's start: the track and the drone's state after ``env.reset``."""

    track: NpTrack
    qpos: np.ndarray  # (7,)
    qvel: np.ndarray  # (6,)
    prev_action: np.ndarray  # (4,)

    @classmethod
    def from_state(cls, state: Any, index: int | None = None) -> Start:
        """From a (batched, then ``index`` picks one) JAX env state."""
        pick = (lambda x: x) if index is None else (lambda x: x[index])
        d = state.pipeline_state
        return cls(
            NpTrack.from_track(state.info["track"], index),
            pick(np.asarray(d.qpos, np.float64)),
            pick(np.asarray(d.qvel, np.float64)),
            pick(np.asarray(state.info["prev_action"], np.float32)),
        )


def eval_starts(env: Any, episodes: int, seed: int, first: int | None = None):
    """The starts of ``fars-eval``'s episodes for ``--episodes``/``--seed`` (its key
    scheme: ``split(PRNGKey(seed), episodes)``), the first ``first`` of them."""
    import jax

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)[:first]
    s = jax.device_get(jax.jit(jax.vmap(env.reset))(keys))
    return [Start.from_state(s, i) for i in range(len(s.pipeline_state.qpos))]


@dataclasses.dataclass(frozen=True)
class Flight:
    """One C-engine episode."""

    gates_passed: int
    collision: bool
    lap_steps: int  # steps to pass the last gate, -1 if never
    qpos: np.ndarray  # (T + 1, 7) including the start
    end: str  # "lap", "collision", "miss", "out_of_bounds", "nonfinite", "time"
    gates: np.ndarray  # (T + 1,) gates passed so far, per step (the video's colours)
    track: NpTrack
    hit: str = ""  # at a collision: what the drone touched ("gate1_left", "floor")
    speed: float = 0.0  # m/s: at a collision just before the contact, else at the end


VIDEO_OF: dict[str, Callable[[Flight], bool]] = {
    "first": lambda f: True,
    "crashes": lambda f: f.collision,
    "laps": lambda f: f.lap_steps > 0,
}
"""What ``--video N`` renders: the first N flights, crashed ones, finished laps."""


def fly(
    model: mujoco.MjModel,
    policy: Callable[[np.ndarray], np.ndarray],
    start: Start,
    cfg: EnvConfig,
    episode_length: int,
) -> Flight:
    """Fly one episode with ``mujoco.mj_step``, ``cfg.decimation`` physics steps
    per action (the env's control rate).

    ``policy``: obs (1, 33) -> action (1, 4).
    """
    data = mujoco.MjData(model)
    track = start.track
    hover = cfg.drone.hover_ctrl
    data.qpos[:] = start.qpos
    data.qvel[:] = start.qvel
    data.ctrl[:] = hover
    data.act[:] = hover
    data.mocap_pos[:] = track.gate_pos
    data.mocap_quat[:] = track.gate_quat
    k, phase, gates = 0, RACING, 0
    prev_action = start.prev_action
    path, gate_path = [data.qpos.copy()], [0]
    low, high = np.asarray(ARENA_LOW), np.asarray(ARENA_HIGH)
    end, lap, collided, touched, contact_speed = "time", -1, False, "", 0.0
    for step in range(episode_length):
        obs = observation(data.qpos, data.qvel, track, k, phase, prev_action, cfg)
        action = np.asarray(policy(obs[None]), np.float32).reshape(-1)
        if not np.all(np.isfinite(action)):
            action = np.zeros_like(action)
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        data.ctrl[:] = action_to_ctrl(action, hover, cfg.action_mapping)
        p_prev = data.qpos[:3].copy()
        collided = finite = False
        for _ in range(cfg.decimation):  # the action is held, as in env.step
            speed = float(np.linalg.norm(data.qvel[:3]))  # before a contact's push
            mujoco.mj_step(model, data)
            finite = np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
            if not finite:  # a non-finite end is not a collision (env.step's rule)
                collided = False
                break
            # mj_step detects contacts before integrating, as mjx.step does
            touching = data.contact.dist[: data.ncon] < 0
            if np.any(touching) and not collided:
                touched, contact_speed = _touched(model, data, touching), speed
            collided |= bool(np.any(touching))
        path.append(data.qpos.copy())
        if not finite:
            gate_path.append(gates)
            end = "nonfinite"
            break
        p = data.qpos[:3]
        passed = miss = False
        # A contact during the step comes before its crossing: neither a pass nor a
        # miss (env.step's rule); a gate passed on a step that ends the episode
        # otherwise still counts
        if phase == RACING and not collided:
            passed, miss = gate_crossing(p_prev, p, track, k, cfg.pass_margin)
        gates += int(passed)
        gate_path.append(gates)
        k += int(passed)
        if phase == RACING and k >= track.num_gates:
            phase = HOVER
        prev_action = action
        oob = bool(np.any(p < low) or np.any(p > high))
        if gates >= track.num_gates:  # fars-eval stops at the lap
            lap = step + 1
        for name, hit in (
            ("collision", collided),
            ("miss", miss and cfg.miss_ends_episode > 0.5),
            ("out_of_bounds", oob),
            ("lap", lap > 0),
        ):
            if hit:
                end = name
                break
        if end != "time":
            break
    return Flight(
        gates,
        collided,
        lap,
        np.asarray(path),
        end,
        np.asarray(gate_path),
        track,
        touched if collided else "",
        contact_speed if collided else float(np.linalg.norm(data.qvel[:3])),
    )


def _touched(model: mujoco.MjModel, data: mujoco.MjData, touching: np.ndarray) -> str:
    """Names of the geoms the drone's contacts with negative distance touch
    (``touching``: (ncon,) bool), "+"-joined: "gate2_left", "floor"."""
    drone = model.body("drone").id
    names = set()
    for c in np.nonzero(touching)[0]:
        for g in (data.contact.geom1[c], data.contact.geom2[c]):
            if model.geom_bodyid[g] != drone:
                names.add(
                    mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or str(g)
                )
    return "+".join(sorted(names))


def policy_env(metadata: dict[str, Any], scenario: str | None = None):
    """The racing env an exported policy was trained for (its ``env_overrides``),
    on ``scenario`` (default: the one it was trained on)."""
    from fars_jax.env import make

    return make(
        scenario or metadata["scenario"],
        metadata.get("reward", "nonfuzzy"),
        **metadata.get("env_overrides", {}),
    )


def replay(
    policy_path: str | Path,
    scenario: str | None = None,
    episodes: int = 100,
    seed: int = 1_000_003,
    eval_episodes: int | None = None,
) -> tuple[list[Flight], Any]:
    """Fly an exported policy on ``fars-eval``'s tracks; returns (flights, env).

    Args:
        eval_episodes: the ``--episodes`` of the fars-eval run to match (its keys
            depend on it); default ``episodes``. The first ``episodes`` are flown.
    """
    from fars_jax.export import load_policy, read_metadata

    meta = read_metadata(policy_path)
    policy = load_policy(policy_path)
    env = policy_env(meta, scenario)
    model = env.mj_model
    starts = eval_starts(env, eval_episodes or episodes, seed, first=episodes)
    flights = [fly(model, policy, s, env.config, env.episode_length) for s in starts]
    return flights, env


def per_gate_success(flights: Sequence[Flight], num_gates: int) -> list[float]:
    """Fraction of episodes that passed gate g, g = 0 .. num_gates - 1 (fars-eval's
    ``per_gate_success``)."""
    gates = np.array([f.gates_passed for f in flights])
    return [float(np.mean(gates > g)) for g in range(num_gates)]


def collision_sites(flights: Sequence[Flight]) -> dict[str, int]:
    """Collisions counted by what was touched, relative to the gate being flown at:
    "active gate left", "passed gate top" (the one just passed), "gate 5 right"
    (another), "floor"; most frequent first."""
    import re

    counts: dict[str, int] = {}
    for f in flights:
        if not f.collision:
            continue
        for name in f.hit.split("+"):
            m = re.fullmatch(r"gate(\d+)_(\w+)", name)
            if m is None:
                site = name or "unknown"
            else:
                g, bar = int(m.group(1)), m.group(2)
                rel = {f.gates_passed: "active gate", f.gates_passed - 1: "passed gate"}
                site = f"{rel.get(g, f'gate {g}')} {bar}"
            counts[site] = counts.get(site, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _reference(p: argparse.ArgumentParser, args: argparse.Namespace) -> dict:
    """The eval.json run that ``args.policy`` came from (its metadata's run index);
    sets ``args.seed`` / ``args.eval_episodes`` / ``args.episodes`` / ``args.scenario``
    to its tracks.
    Bad input ends in ``p.error`` (exit 2)."""
    import json

    from fars_jax.export import read_metadata

    if not args.against.is_file():
        p.error(
            f"--against {args.against} not found; fars-eval DIR writes DIR/eval.json"
        )
    try:
        ev = json.loads(args.against.read_text())
        runs, seed, episodes = ev["runs"], int(ev["seed"]), int(ev["episodes"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        p.error(f"--against {args.against} is not a fars-eval eval.json ({err})")
    if ev.get("policy", "mode") != "mode":  # files before the key scored the mode
        p.error(
            f"--against {args.against} scored the policy's {ev['policy']}; the replay "
            "flies its mode: give the folder's eval.json"
        )
    meta = read_metadata(args.policy)
    # files from before the keys flew (and exported) the last weights
    flown, exported = ev.get("weights", "last"), meta.get("weights", "last")
    if flown != exported:
        p.error(
            f"--against {args.against} flew the {flown} weights, {args.policy} holds "
            f"the {exported} ones: export with fars-export --weights {flown}, or "
            f"score with fars-eval --weights {exported}"
        )
    run = int(meta["run_index"])
    if run >= len(runs) or (runs[run]["reward"], runs[run]["seed"]) != (
        meta["reward"],
        meta["seed"],
    ):
        p.error(
            f"--against {args.against}: its run {run} is not the policy's "
            f"({meta['reward']} seed {meta['seed']}); give the eval.json of the "
            "folder the policy was exported from"
        )
    scenario = runs[run].get("scenario")  # its tracks' (fars-eval --scenario: not
    if scenario is not None:  # necessarily the one it was trained on)
        if args.scenario not in (None, scenario):
            p.error(
                f"--scenario {args.scenario}: --against {args.against} scored this "
                f"run on {scenario}'s tracks"
            )
        args.scenario = scenario
    if args.episodes is None:
        args.episodes = episodes
    if args.episodes > episodes:
        p.error(f"--episodes {args.episodes} > the {episodes} episodes of --against")
    args.seed, args.eval_episodes = seed, episodes
    return {"per_gate_success": runs[run]["per_gate_success"], "episodes": episodes}


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        prog="python -m fars_jax.replay",
        description="Fly an exported policy (fars-export) in MuJoCo's C engine on "
        "fars-eval's tracks and print the per-gate success.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("policy", type=Path, help="FILE.onnx or FILE.npz from fars-export")
    p.add_argument(
        "--scenario", default=None, help="easy|medium|hard (default: as trained)"
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="episodes to fly (default: 100, or every episode of --against)",
    )
    p.add_argument("--seed", type=int, default=1_000_003, help="fars-eval's --seed")
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        help="fars-eval's --episodes whose tracks to fly (default: --episodes)",
    )
    p.add_argument(
        "--against",
        type=Path,
        default=None,
        metavar="EVAL_JSON",
        help="a fars-eval eval.json of the policy's run folder: fly its tracks (its "
        "--seed and --episodes; --episodes may fly fewer) and print its per-gate "
        "success and the difference beside the replay's",
    )
    p.add_argument(
        "--video",
        type=int,
        default=None,
        metavar="N",
        help="render the first N flights (MuJoCo's renderer, fars-eval --video's "
        "gate colours and overlay) into --out",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="with --video: FILE.mp4 or FILE.gif (default: beside the policy, "
        "POLICY_replay.mp4); FILE.json beside it says which flights it shows",
    )
    p.add_argument("--camera", choices=CAMERAS, default="chase")
    p.add_argument(
        "--video-of",
        choices=VIDEO_OF,
        default="first",
        help="with --video: the first N flights, or the first N that crashed, or "
        "that finished the lap",
    )
    args = p.parse_args(argv)
    if not args.policy.is_file():
        p.error(f"{args.policy} not found; export one with fars-export DIR --out FILE")
    reference = None
    if args.against is not None:
        reference = _reference(p, args)
    elif args.episodes is None:
        args.episodes = 100
    from fars_jax.env import SCENARIOS

    if args.scenario is not None and args.scenario not in SCENARIOS:
        p.error(f"unknown --scenario {args.scenario!r}; valid: {', '.join(SCENARIOS)}")
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.eval_episodes is not None and args.eval_episodes < args.episodes:
        p.error("--eval-episodes must be >= --episodes")
    if args.video is None and args.out is not None:
        p.error("--out names the --video file; add --video N")
    if args.video is None and args.video_of != "first":
        p.error("--video-of chooses what a --video shows; add --video N")
    if args.video is not None:
        if not 1 <= args.video <= args.episodes:
            p.error(
                f"--video {args.video} must be in 1..--episodes ({args.episodes}): "
                "the video shows the first flights flown"
            )
        args.out = args.out or args.policy.with_name(f"{args.policy.stem}_replay.mp4")
        from fars_jax.export import ExportError
        from fars_jax.render import RenderError, check_video_args

        try:  # before flying, so a bad path costs nothing
            check_video_args(args.out, args.camera)
        except (ExportError, RenderError) as err:
            p.error(str(err))
    t0 = time.perf_counter()
    flights, env = replay(
        args.policy, args.scenario, args.episodes, args.seed, args.eval_episodes
    )
    n = env.scenario.num_gates
    rates = per_gate_success(flights, n)
    ends: dict[str, int] = {}
    for f in flights:
        ends[f.end] = ends.get(f.end, 0) + 1
    print(
        f"{env.scenario.name}: {len(flights)} episodes (seed {args.seed}) in "
        f"MuJoCo {mujoco.__version__} C engine"
    )
    print("gate      " + " ".join(f"{g:>6}" for g in range(n)))
    print("success   " + " ".join(f"{r:>6.1%}" for r in rates))
    if reference is not None:
        want = reference["per_gate_success"]
        print("fars-eval " + " ".join(f"{r:>6.1%}" for r in want))
        gap = [100.0 * (a - b) for a, b in zip(rates, want, strict=True)]
        print("diff (pp) " + " ".join(f"{g:>+6.1f}" for g in gap))
        print(
            f"largest gap {max(abs(g) for g in gap):.1f} points "
            f"(fars-eval over {reference['episodes']} episodes, the replay over "
            f"{len(flights)} of them)"
        )
    print(
        f"mean gates passed {np.mean([f.gates_passed for f in flights]):.2f}, "
        f"collision rate {np.mean([f.collision for f in flights]):.1%}, ends: "
        + ", ".join(f"{k} {v}" for k, v in sorted(ends.items()))
    )
    sites = collision_sites(flights)
    if sites:
        crash_speed = np.mean([f.speed for f in flights if f.collision])
        print(
            "collisions by what was touched: "
            + ", ".join(f"{k} {v}" for k, v in sites.items())
            + f"; mean speed at contact {crash_speed:.1f} m/s"
        )
    if args.video is not None:
        from fars_jax.render import RenderError

        keep = VIDEO_OF[args.video_of]
        chosen = [e for e, f in enumerate(flights) if keep(f)][: args.video]
        if not chosen:
            sys.exit(
                f"python -m fars_jax.replay: no {args.video_of} among the "
                f"{len(flights)} episodes flown, nothing rendered; fly more "
                "(--episodes) or choose another --video-of"
            )
        try:
            rows = flights_video(
                [flights[e] for e in chosen],
                env,
                args.policy,
                args.out,
                args.camera,
                args.seed,
                args.eval_episodes or args.episodes,
                episodes=chosen,
            )
        except RenderError as err:
            p.error(str(err))
        print(
            f"wrote {args.out} ({len(rows)} flight(s): episodes "
            f"{', '.join(map(str, chosen))}; camera {args.camera}; "
            f"{args.out.with_suffix('.json')} says what each did)"
        )
    print(f"({time.perf_counter() - t0:.1f}s)", file=sys.stderr)


def flights_video(
    flights: Sequence[Flight],
    env: Any,
    policy_path: Path,
    out: Path,
    camera: str = "chase",
    seed: int = 1_000_003,
    eval_episodes: int | None = None,
    episodes: Sequence[int] | None = None,
) -> list[dict[str, Any]]:
    """Render C-engine ``flights`` (episodes ``episodes``, default 0..len-1, of the
    replay on fars-eval's ``eval_episodes`` tracks for ``seed``) into ``out`` with
    ``fars_jax.render``; returns the rows written beside it in FILE.json."""
    from fars_jax.export import read_metadata
    from fars_jax.render import Episode, write_clips

    meta = read_metadata(policy_path)
    name = f"{meta['reward']}/seed{meta['seed']}"
    clips, rows = [], []
    episodes = range(len(flights)) if episodes is None else episodes
    for e, f in zip(episodes, flights, strict=True):
        label = f"{name}  episode {e} (eval seed {seed}), MuJoCo C replay"
        clips.append(
            Episode(f.qpos, f.gates, f.track, env.dt, label, f.collision, f.lap_steps)
        )
        rows.append(
            {
                "episode": e,
                "gates_passed": f.gates_passed,
                "collision": f.collision,
                "lap_steps": f.lap_steps,
                "end": f.end,
            }
        )
    info = {
        "policy": str(policy_path),
        "engine": f"MuJoCo {mujoco.__version__} C",
        "scenario": env.scenario.name,
        "seed": seed,
        "episodes": eval_episodes or len(flights),
        "camera": camera,
        "clips": rows,
    }
    write_clips(env.mj_model, clips, out, camera, info)
    return rows


if __name__ == "__main__":
    main()
