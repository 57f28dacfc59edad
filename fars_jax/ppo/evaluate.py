"""Evaluation of trained runs on fresh random tracks: by default the deterministic
policy (the distribution's mode, the protocol's), or its mean action, or samples of
the stochastic policy training runs (`EVAL_POLICIES`).

All runs of a folder and a batch of episodes are evaluated as one vmapped program. An
episode ends at termination (crash, miss, leaving the arena), at the time limit, or
when the lap is complete: the per-gate statistics are then known, so the hover phase
is not simulated (it is trained, but not scored by ``fars-eval``).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from fars_jax.ppo.checkpoint import select_run
from fars_jax.ppo.run import load_run
from fars_jax.ppo.train import RunState, Trainer


@dataclasses.dataclass(frozen=True)
class EpisodeOutcomes:
    """Per-episode outcomes, numpy arrays of shape (runs, episodes)."""

    gates_passed: np.ndarray  # int, gates passed before the episode ended
    collision: np.ndarray  # bool, ended by a contact with a gate frame or the floor
    lap_steps: np.ndarray  # int, steps to pass the last gate (-1 if never)
    end: np.ndarray  # int, index into END_REASONS


END_REASONS: tuple[str, ...] = (
    "lap",
    "collision",
    "miss",
    "out_of_bounds",
    "nonfinite",
    "time",
)
"""How an evaluation episode ends (`EpisodeOutcomes.end`): the lap completed, a
contact, a miss (where a miss ends the episode), leaving the arena, a non-finite
state, the time limit."""


def end_reason(metrics: dict[str, jax.Array], finished: jax.Array) -> jax.Array:
    """The `END_REASONS` index of a step that ends an episode (int32, batch shape):
    the lap first, then the first event the env reports."""
    code = jnp.full(finished.shape, END_REASONS.index("time"), jnp.int32)
    for name, key in (
        ("nonfinite", "nonfinite"),
        ("out_of_bounds", "out_of_bounds"),
        ("miss", "miss"),
        ("collision", "collision"),
    ):  # reversed precedence: the later where wins
        code = jnp.where(metrics[key] > 0, END_REASONS.index(name), code)
    return jnp.where(finished, END_REASONS.index("lap"), code)


EVAL_POLICIES: tuple[str, ...] = ("mode", "mean", "sample")
"""Which action a run's policy takes in an evaluation (`fars-eval --policy`): the
distribution's mode (Brax's deterministic policy, tanh of the Gaussian's mean; the
protocol's), its mean (the expected action of the stochastic policy,
`expected_action`), or a sample (the actions training draws, a noise stream per
episode); the last two with the std of the checkpoint's iteration (``noise_final``:
`Trainer.noise_scale_now`)."""

NOISE_STREAM = 0x5EED
"""Folded into an episode's key for its action noise (``policy="sample"``), so that
the noise is independent of the track drawn from the same key."""

QUADRATURE_NODES = 16
"""Gauss-Hermite nodes per action dimension of `expected_action` (tanh-normal)."""


def eval_file_name(
    policy: str = EVAL_POLICIES[0],
    scenario: str | None = None,
    weights: str | None = None,
) -> str:
    """The file fars-eval writes into a run folder: ``eval.json``; ``eval_S.json``
    for another scenario S; a policy other than the mode adds ``_<policy>``, weights
    named (`fars_jax.ppo.run.POLICY_WEIGHTS`; None: the folder's) ``_<weights>``."""
    stem = "eval" if scenario is None else f"eval_{scenario}"
    parts = [stem]
    if policy != EVAL_POLICIES[0]:
        parts.append(policy)
    if weights is not None:
        parts.append(weights)
    return "_".join(parts) + ".json"


def check_policy(policy: str) -> None:
    """ValueError naming `EVAL_POLICIES` unless ``policy`` is one of them."""
    if policy not in EVAL_POLICIES:
        raise ValueError(
            f"unknown evaluation policy {policy!r}; valid: {', '.join(EVAL_POLICIES)}"
        )


def expected_action(dist: Any, logits: jax.Array) -> jax.Array:
    """E[clip(postprocess(x), -1, 1)] for x ~ ``dist.create_dist(logits)`` [..., A]:
    the mean action of the stochastic policy, per (independent) dimension. For Brax's
    tanh-normal a Gauss-Hermite sum (the clip is a no-op after tanh); for rl_games'
    Gaussian (`gaussian.GaussianDistribution`, clipped by the env) the clipped
    normal's closed form (the clip's kink defeats a quadrature)."""
    from fars_jax.ppo.gaussian import GaussianDistribution

    normal = dist.create_dist(logits)
    loc, scale = normal.loc, normal.scale
    if isinstance(dist, GaussianDistribution):
        lo, hi = (-1.0 - loc) / scale, (1.0 - loc) / scale
        cdf_lo, cdf_hi = jax.scipy.stats.norm.cdf(lo), jax.scipy.stats.norm.cdf(hi)
        pdf_lo, pdf_hi = jax.scipy.stats.norm.pdf(lo), jax.scipy.stats.norm.pdf(hi)
        inside = loc * (cdf_hi - cdf_lo) + scale * (pdf_lo - pdf_hi)
        return inside - cdf_lo + (1.0 - cdf_hi)
    nodes, weights = np.polynomial.hermite.hermgauss(QUADRATURE_NODES)
    x = loc[..., None] + scale[..., None] * (np.sqrt(2.0) * nodes)
    actions = jnp.clip(dist.postprocess(x), -1.0, 1.0)
    return jnp.sum(actions * (weights / np.sqrt(np.pi)), axis=-1)


def make_episode_fn(trainer: Trainer, policies: Sequence[str] = ("mode",)):
    """``(run_state, keys (E, 2), which ()) -> (gates, collision, lap_steps, end)``,
    each (E,) (``end``: `END_REASONS` index), flown with ``policies[which]``.

    Pure and unbatched over runs (the caller vmaps, ``which`` unbatched); episodes are
    vmapped inside. ``policies`` are `EVAL_POLICIES`; with several, the action is a
    `jax.lax.switch` on the traced ``which``, so one compiled program scores them all
    (with one, no switch: the program of that policy alone). With ``"sample"`` step t
    of episode e draws its action with ``fold_in(fold_in(keys[e], NOISE_STREAM), t)``:
    the same noise for every run and for any batching of the episodes.
    """
    if not policies:
        raise ValueError(
            f"no evaluation policy given; valid: {', '.join(EVAL_POLICIES)}"
        )
    for policy in policies:
        check_policy(policy)

    def episodes(state: RunState, keys: jax.Array, which: jax.Array):
        env = trainer.env_for(state)
        mode_pi = trainer.policy(state, deterministic=True)
        sample_pi = trainer.policy(state, deterministic=False)
        fold_in = jax.vmap(jax.random.fold_in, in_axes=(0, None))
        noise = fold_in(keys, NOISE_STREAM)

        def mode(obs: jax.Array, step: jax.Array) -> jax.Array:
            return mode_pi(obs, jax.random.PRNGKey(0))[0]  # no noise, one batched call

        def mean(obs: jax.Array, step: jax.Array) -> jax.Array:
            logits = trainer.policy_logits(state, obs)
            dist = trainer.networks.parametric_action_distribution
            return expected_action(dist, logits)

        def sample(obs: jax.Array, step: jax.Array) -> jax.Array:
            return jax.vmap(lambda o, k: sample_pi(o, k)[0])(obs, fold_in(noise, step))

        by_name = {"mode": mode, "mean": mean, "sample": sample}
        branches = [by_name[p] for p in policies]

        def act(obs: jax.Array, step: jax.Array) -> jax.Array:
            if len(branches) == 1:
                return branches[0](obs, step)
            return jax.lax.switch(which, branches, obs, step)

        env_state = jax.vmap(env.reset)(keys)
        num_gates = env_state.info["track"].num_gates
        n = keys.shape[0]

        def cond(carry):
            step, _, alive, *_ = carry
            return (step < env.episode_length) & jnp.any(alive)

        def body(carry):
            step, s, alive, gates, collided, lap, end = carry
            s = jax.vmap(env.step)(s, act(s.obs, step))
            g = s.metrics["gates_passed"].astype(jnp.int32)
            gates = jnp.where(alive, g, gates)
            finished = alive & (g >= num_gates)
            lap = jnp.where(finished, step + 1, lap)
            collided = collided | (alive & (s.done > 0) & (s.metrics["collision"] > 0))
            ends = alive & ((s.done > 0) | finished)
            end = jnp.where(ends, end_reason(s.metrics, finished), end)
            alive = alive & (s.done == 0) & ~finished
            return step + 1, s, alive, gates, collided, lap, end

        carry = (
            jnp.zeros((), jnp.int32),
            env_state,
            jnp.ones((n,), bool),
            jnp.zeros((n,), jnp.int32),
            jnp.zeros((n,), bool),
            -jnp.ones((n,), jnp.int32),
            jnp.full((n,), END_REASONS.index("time"), jnp.int32),
        )
        _, _, _, gates, collided, lap, end = jax.lax.while_loop(cond, body, carry)
        return gates, collided, lap, end

    return episodes


def evaluate_runs(
    trainer: Trainer,
    states: RunState,
    episodes: int,
    seed: int = 1_000_003,
    batch_size: int | None = None,
    progress: bool = False,
    devices: int = 1,
    policy: str = "mode",
) -> EpisodeOutcomes:
    """`evaluate_policies` with the one ``policy``: its `EpisodeOutcomes`."""
    return evaluate_policies(
        trainer, states, episodes, (policy,), seed, batch_size, progress, devices
    )[policy]


def evaluate_policies(
    trainer: Trainer,
    states: RunState,
    episodes: int,
    policies: Sequence[str] = ("mode",),
    seed: int = 1_000_003,
    batch_size: int | None = None,
    progress: bool = False,
    devices: int = 1,
) -> dict[str, EpisodeOutcomes]:
    """Evaluate every stacked run on ``episodes`` fresh tracks with each of
    ``policies``, in batches, one compiled program for all of them.

    Args:
        trainer: built for the run folder's environment and config.
        states: stacked RunState, leading axis = runs.
        episodes: episodes per run; every run sees the same tracks (paired comparison),
            and every policy too.
        policies: distinct `EVAL_POLICIES` (`make_episode_fn`).
        seed: seed of the evaluation tracks (independent of the training keys).
        batch_size: episodes per compiled call (default: all at once on a GPU, 512
            on CPU).
        progress: print a line to stderr after each batch (the first includes the
            compilation).
        devices: spread the runs over this many local devices (padded with copies
            of the last run, dropped from the outcomes; `fars_jax.ppo.devices`).

    Returns:
        {policy: EpisodeOutcomes}, in the order of ``policies``.
    """
    import sys
    import time

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    policies = tuple(policies)
    if len(set(policies)) != len(policies):
        raise ValueError(f"evaluation policies repeat: {', '.join(policies)}")
    if batch_size is None:
        batch_size = episodes if jax.default_backend() != "cpu" else min(episodes, 512)
    num_runs = jax.tree.leaves(states)[0].shape[0]
    per_runs = jax.vmap(make_episode_fn(trainer, policies), in_axes=(0, None, None))
    if devices > 1:
        from jax.sharding import PartitionSpec as P

        from fars_jax.ppo import devices as dev

        states, mesh = dev.spread_runs(states, devices)
        fn = jax.jit(dev.over_runs(per_runs, mesh, in_specs=(P(dev.AXIS), P(), P())))
    else:
        fn = jax.jit(per_runs)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    result: dict[str, EpisodeOutcomes] = {}
    t0 = time.perf_counter()
    for which, policy in enumerate(policies):
        out: list[tuple[np.ndarray, ...]] = []
        for start in range(0, episodes, batch_size):
            batch = keys[start : start + batch_size]
            if batch.shape[0] < batch_size:  # pad to one compiled shape, then trim
                pad = jnp.repeat(batch[-1:], batch_size - batch.shape[0], axis=0)
                batch_padded = jnp.concatenate([batch, pad])
            else:
                batch_padded = batch
            res = jax.device_get(fn(states, batch_padded, jnp.int32(which)))
            out.append(tuple(np.asarray(r)[:num_runs, : batch.shape[0]] for r in res))
            if progress:
                done = min(start + batch_size, episodes)
                named = "" if len(policies) == 1 else f", policy {policy}"
                print(
                    f"evaluated {done}/{episodes} episodes of {num_runs} run(s){named} "
                    f"({time.perf_counter() - t0:.0f} s)",
                    file=sys.stderr,
                    flush=True,
                )
        gates, collided, lap, end = (
            np.concatenate(parts, axis=1) for parts in zip(*out, strict=True)
        )
        result[policy] = EpisodeOutcomes(
            gates_passed=gates, collision=collided, lap_steps=lap, end=end
        )
    return result


def run_group(run: dict[str, Any]) -> str:
    """What a run's seeds are pooled under: its formulation, and in a sweep its
    variant, ``"mamdani [vd=2.0]"``."""
    if "variant" not in run:
        return str(run["reward"])
    return f"{run['reward']} [{run['variant_label']}]"


def split_run_group(group: str) -> tuple[str, str]:
    """`run_group`'s inverse: ``"mamdani [vd=2.0]"`` -> ``("mamdani", "vd=2.0")``,
    a formulation without a variant -> ``(formulation, "")``."""
    reward, _, label = group.partition(" [")
    return reward, label.removesuffix("]")


def summarize(
    outcomes: EpisodeOutcomes,
    runs: Sequence[dict[str, Any]],
    num_gates: int | Sequence[int],
    dt: float,
    scenarios: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The eval.json body: per run and per formulation (per formulation and variant
    in a sweep, `run_group`; mean/min/max over seeds).

    Args:
        num_gates: gates of the track, or of each run's track (a scenario sweep).
        scenarios: each run's scenario, recorded in its row (None: not recorded).
    """
    if isinstance(num_gates, int):
        num_gates = [num_gates] * len(runs)
    per_run = []
    for i, run in enumerate(runs):
        gates = outcomes.gates_passed[i]
        laps = outcomes.lap_steps[i]
        per_gate = [float(np.mean(gates > g)) for g in range(num_gates[i])]
        done = laps >= 0
        per_run.append(
            {
                **({} if scenarios is None else {"scenario": scenarios[i]}),
                "seed": run["seed"],
                "reward": run["reward"],
                **{k: run[k] for k in ("variant", "variant_label") if k in run},
                "group": run_group(run),
                "per_gate_success": per_gate,
                "final_gate_success": per_gate[-1],
                "mean_gates_passed": float(np.mean(gates)),
                "collision_rate": float(np.mean(outcomes.collision[i])),
                "end_rates": {
                    name: float(np.mean(outcomes.end[i] == k))
                    for k, name in enumerate(END_REASONS)
                },
                "mean_lap_time": float(np.mean(laps[done]) * dt)
                if done.any()
                else None,
            }
        )
    formulations: dict[str, Any] = {}
    keys = (
        "final_gate_success",
        "mean_gates_passed",
        "collision_rate",
        "mean_lap_time",
    )
    for name in dict.fromkeys(r["group"] for r in per_run):
        rows = [r for r in per_run if r["group"] == name]
        summary: dict[str, Any] = {"seeds": [r["seed"] for r in rows]}
        for key in keys:
            vals = [r[key] for r in rows if r[key] is not None]
            summary[key] = (
                {
                    "mean": float(np.mean(vals)),
                    "min": float(np.min(vals)),
                    "max": float(np.max(vals)),
                }
                if vals
                else None
            )
        gate_matrix = np.array([r["per_gate_success"] for r in rows])
        summary["per_gate_success"] = {
            "mean": gate_matrix.mean(0).tolist(),
            "min": gate_matrix.min(0).tolist(),
            "max": gate_matrix.max(0).tolist(),
        }
        summary["end_rates"] = {
            k: float(np.mean([r["end_rates"][k] for r in rows])) for k in END_REASONS
        }
        formulations[name] = summary
    return {"runs": per_run, "formulations": formulations}


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of eval.json for the terminal."""
    lines = [
        f"{'reward':<10} {'seed':>6} {'final gate':>11} {'gates':>7} "
        f"{'collision':>10} {'lap time':>9}",
    ]
    for r in result["runs"]:
        lap = "-" if r["mean_lap_time"] is None else f"{r['mean_lap_time']:.2f}s"
        name = r.get("group", r["reward"])
        lines.append(
            f"{name:<10} {r['seed']:>6} {r['final_gate_success']:>10.1%} "
            f"{r['mean_gates_passed']:>7.2f} {r['collision_rate']:>9.1%} {lap:>9}"
        )
    for name, s in result["formulations"].items():
        f = s["final_gate_success"]
        lines.append(
            f"{name:<10} {'all':>6} {f['mean']:>10.1%}  (min {f['min']:.1%}, "
            f"max {f['max']:.1%} over {len(s['seeds'])} seeds)"
        )
        if "end_rates" in s:
            ends = ", ".join(f"{k} {v:.1%}" for k, v in s["end_rates"].items() if v)
            lines.append(f"{'':<10} {'ends':>6}  {ends}")
    return "\n".join(lines)


def trajectory_program(trainer: Trainer) -> Callable:
    """The jitted flight of `rollout_trajectories` for any run of ``trainer``:
    ``(state, keys (N, 2)) -> (track, start, pos, alive, gates_passed)``, N tracks.

    The run state is an argument, not a constant, so one compilation flies every run
    of a folder (the figures stage flies a one-program study's best run of each
    scenario: one program, not three).
    """
    episode_length = trainer.env.episode_length

    def fly(state: RunState, keys: jax.Array):
        env = trainer.env_for(state)
        policy = trainer.policy(state, deterministic=True)
        s0 = jax.vmap(env.reset)(keys)

        def step(carry, _):
            s, alive = carry
            action, _ = policy(s.obs, jax.random.PRNGKey(0))
            s = jax.vmap(env.step)(s, action)
            out = (s.pipeline_state.qpos[:, :3], alive, s.metrics["gates_passed"])
            return (s, alive & (s.done == 0)), out

        _, (pos, alive, gates) = jax.lax.scan(
            step, (s0, jnp.ones(keys.shape[:1], bool)), None, length=episode_length
        )
        return s0.info["track"], s0.pipeline_state.qpos[:, :3], pos, alive, gates

    return jax.jit(fly)


def rollout_trajectories(
    trainer: Trainer,
    state: RunState,
    num_tracks: int,
    seed: int = 0,
    program: Callable | None = None,
) -> dict[str, Any]:
    """Fly one run's deterministic policy on ``num_tracks`` fresh tracks
    (``program``: `trajectory_program` of ``trainer``, made here when None).

    Returns numpy arrays: ``pos`` (N, T, 3), ``alive`` (N, T) (True while the episode
    runs, including the step that ends it), ``gates_passed`` (N, T), ``gate_pos``
    (N, G, 3), ``gate_yaw`` (N, G), and scalars ``gate_radius``, ``num_gates``.
    """
    if program is None:
        program = trajectory_program(trainer)
    keys = jax.random.split(jax.random.PRNGKey(seed), num_tracks)
    track, start, pos, alive, gates = jax.device_get(program(state, keys))
    pos = np.concatenate([np.asarray(start)[None], np.asarray(pos)], axis=0)
    alive = np.concatenate([np.ones((1, num_tracks), bool), np.asarray(alive)], axis=0)
    gates = np.concatenate([np.zeros((1, num_tracks)), np.asarray(gates)], axis=0)
    return {
        "pos": pos.swapaxes(0, 1),
        "alive": alive.swapaxes(0, 1),
        "gates_passed": gates.swapaxes(0, 1).astype(int),
        "gate_pos": np.asarray(track.gate_pos),
        "gate_yaw": np.asarray(track.gate_yaw),
        "gate_radius": float(np.asarray(track.gate_radius).reshape(-1)[0]),
        "num_gates": int(np.asarray(track.num_gates).reshape(-1)[0]),
    }


class FolderTrajectories:
    """`trajectories` for several runs of the same folders: each folder's checkpoint
    is restored and its flight compiled once (per track count), then reused
    (a 45-run study's checkpoint is large; restoring and compiling per figure was
    most of the figures stage, docs/PERFORMANCE.md). Call it as `trajectories`.
    """

    def __init__(self) -> None:
        self._loaded: dict[Path, Any] = {}
        self._programs: dict[Path, Callable] = {}
        # `prepare` may run on another thread: one flight at a time, so a call waits
        # for a folder's preparation instead of restoring and compiling it again
        self._lock = threading.Lock()

    def __call__(
        self,
        run_dir: str | Path,
        run_index: int = 0,
        num_tracks: int = 4,
        seed: int = 0,
    ) -> dict[str, Any]:
        key = Path(run_dir).resolve()
        with self._lock:
            if key not in self._loaded:
                self._loaded[key] = load_run(key)
            loaded = self._loaded[key]
            if key not in self._programs:
                self._programs[key] = trajectory_program(loaded.trainer)
            state = select_run(loaded.states, run_index)
            return rollout_trajectories(
                loaded.trainer, state, num_tracks, seed, self._programs[key]
            )

    def prepare(self, run_dir: str | Path, num_tracks: int = 4, seed: int = 0) -> None:
        """Restore ``run_dir`` and compile its flight of ``num_tracks`` tracks now (by
        flying its run 0 once, discarded), so that later calls only fly: the
        protocol's figures stage has it done on a thread while fars-eval runs."""
        self(run_dir, 0, num_tracks, seed)


def trajectories(
    run_dir: str | Path, run_index: int = 0, num_tracks: int = 4, seed: int = 0
) -> dict[str, Any]:
    """Trajectories of run ``run_index`` of a fars-train folder (see
    ``rollout_trajectories`` for the keys); `FolderTrajectories` for several."""
    return FolderTrajectories()(run_dir, run_index, num_tracks, seed)
