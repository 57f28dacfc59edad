"""A training folder: create or resume it, train chunk by chunk, log, checkpoint.

This is the host-side driver behind ``fars-train``; the numerics live in ``train.py``.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import signal
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from fars_jax.ppo.checkpoint import CheckpointError, Checkpoints, read_json
from fars_jax.ppo.config import HYPER_FIELDS, PPOConfig, PPOHyper
from fars_jax.ppo.distributed import Share
from fars_jax.ppo.train import RunState, Trainer

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
LOGGED_AS: dict[str, str] = {"success": "success_rate"}
"""Metrics whose metrics.jsonl / TensorBoard name differs from the trainer's: the env's
``success`` is a per-step flag (lap done); averaged over the episodes that ended in an
iteration it is the rate of finished laps, logged as ``success_rate``."""


class RunFailedError(RuntimeError):
    """Training stopped (non-finite values); the last good checkpoint is kept."""


def sweep_variants(
    sweep: dict[str, tuple[Any, ...]], skip: Sequence[dict[str, Any]] = ()
) -> list[dict[str, Any]]:
    """The cross product of ``sweep`` (first field outermost), one dict of field
    values per variant, less each variant matching every field of an item of
    ``skip``."""
    names = list(sweep)
    combos = itertools.product(*(sweep[n] for n in names))
    every = [dict(zip(names, combo, strict=True)) for combo in combos]
    return [
        v
        for v in every
        if not any(all(v.get(k) == x for k, x in item.items()) for item in skip)
    ]


def variant_label(values: dict[str, Any]) -> str:
    """A variant's name, ``field=value`` joined by commas ("" for no variant)."""
    return ",".join(f"{k}={v}" for k, v in values.items())


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """What a folder trains: one scenario, the product rewards x variants x seeds.

    ``sweep`` maps traced fields (env, reward weight, fuzzy or PPO scalar:
    `sweepable_fields`) to the values to try; its cross product (first field
    outermost) forms the variants, less those matching an item of
    ``skip_variants`` (each a {field: value} of swept fields; a variant matching all
    of an item's values is left out, so one program can hold one-at-a-time changes
    beside a control). ``fuzzy_spec`` is a user's r_vd system (the JSON of
    ``fars-fuzzy``), replacing the default one of its kind.
    """

    scenario: str
    rewards: tuple[str, ...]
    seeds: tuple[int, ...]
    train: PPOConfig
    env_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    sweep: dict[str, tuple[Any, ...]] = dataclasses.field(default_factory=dict)
    fuzzy_spec: dict[str, Any] | None = None
    skip_variants: tuple[dict[str, Any], ...] = ()

    @property
    def variants(self) -> list[dict[str, Any]]:
        """The sweep's cross product less `skip_variants`, one dict of field values
        per variant."""
        return sweep_variants(self.sweep, self.skip_variants)

    @property
    def runs(self) -> list[dict[str, Any]]:
        """Run order (the stacked axis of every array): rewards outer, then
        variants, seeds inner. Each run: reward, seed and, in a sweep, variant (its
        index), variant_label and the swept values (sweep)."""
        out = []
        for r in self.rewards:
            for i, values in enumerate(self.variants):
                for s in self.seeds:
                    run: dict[str, Any] = {"reward": r, "seed": s}
                    if self.sweep:
                        run.update(
                            variant=i, variant_label=variant_label(values), sweep=values
                        )
                    out.append(run)
        return out

    def to_dict(self) -> dict[str, Any]:
        from fars_jax.env.racing import resolved_env_items

        return {
            "scenario": self.scenario,
            "rewards": list(self.rewards),
            "seeds": list(self.seeds),
            "runs": self.runs,
            "train": self.train.to_dict(),
            "env": dict(self.env_overrides),
            # every env field's value, so a later change of a default cannot change
            # what this folder means (from_dict pins the ones that changed)
            "env_resolved": resolved_env_items(self.env_overrides),
            "sweep": {k: list(v) for k, v in self.sweep.items()},
            "skip_variants": [dict(item) for item in self.skip_variants],
            "fuzzy_spec": self.fuzzy_spec,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SweepSpec:
        """The spec of a config.json. Where it records ``env_resolved``, an env
        field whose default has changed since keeps the recorded value (it joins
        the overrides); older folders mean today's defaults plus their ``env``;
        either keeps the value a field added since had before it existed
        (`fars_jax.env.racing.FIELDS_ADDED`)."""
        from fars_jax.env.racing import pinned_overrides

        try:
            env = pinned_overrides(
                data.get("env_resolved", {}), dict(data.get("env", {}))
            )
            return cls(
                scenario=data["scenario"],
                rewards=tuple(data["rewards"]),
                seeds=tuple(int(s) for s in data["seeds"]),
                train=PPOConfig.from_dict(data["train"]),
                env_overrides=env,
                sweep={k: tuple(v) for k, v in data.get("sweep", {}).items()},
                fuzzy_spec=data.get("fuzzy_spec"),
                skip_variants=tuple(dict(d) for d in data.get("skip_variants", [])),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise CheckpointError(
                f"{CONFIG_FILE} is not a valid run config: {err}"
            ) from err


def sweepable_fields() -> tuple[str, ...]:
    """Every field ``--sweep`` accepts: env / reward-weight / fuzzy (EnvParams) and
    the traced PPO scalars."""
    from fars_jax.env.params import SWEEPABLE_FIELDS

    return SWEEPABLE_FIELDS + HYPER_FIELDS


def run_scenario(spec: SweepSpec, run: dict[str, Any]) -> str:
    """The scenario a run trains and is evaluated on: its swept ``scenario``
    (``--sweep scenario=easy,hard``) or the folder's."""
    from fars_jax.env.params import TRACK_FIELD

    return str(run.get("sweep", {}).get(TRACK_FIELD, spec.scenario))


def check_scenarios(spec: SweepSpec) -> None:
    """Every run's scenario exists, and runs of different gate sizes share a program
    only with analytic contacts (MJX's contacts use the model's gate geoms, built
    for one size).

    Raises:
        ValueError: naming the scenario or the gate sizes and the way out.
    """
    from fars_jax.env.racing import check_scenario_mix, make_config

    names = dict.fromkeys([spec.scenario] + [run_scenario(spec, r) for r in spec.runs])
    check_scenario_mix(list(names), make_config(**spec.env_overrides).contacts)


def run_parameters(spec: SweepSpec, base_params: Any) -> tuple[list[Any], list[Any]]:
    """Per-run EnvParams and PPOHyper (lists in run order) for ``spec``.

    Raises:
        ValueError: a swept field that is not traced (lists the sweepable ones), a
        value of the wrong kind, or scenarios that cannot share the program
        (`check_scenarios`).
    """
    from fars_jax.env.params import as_arrays, set_field

    if base_params is not None:  # a probe env has no scenario
        check_scenarios(spec)
    env_params, hypers = [], []
    for run in spec.runs:
        values = run.get("sweep", {})
        ppo = {k: v for k, v in values.items() if k in HYPER_FIELDS}
        params = base_params
        for name, value in values.items():
            if name not in HYPER_FIELDS:
                params = set_field(params, name, value)
        env_params.append(None if params is None else as_arrays(params))
        hypers.append(PPOHyper.from_config(spec.train, **ppo))
    return env_params, hypers


def check_sweep(spec: SweepSpec) -> None:
    """Validate ``spec.sweep`` and ``spec.fuzzy_spec`` before anything is written.

    Raises:
        ValueError: naming the field or problem and the valid choices.
    """
    from fars_jax.env import make

    env = make(spec.scenario, spec.rewards[0], **spec.env_overrides)
    _check_vd_mode(env.config, spec.sweep)
    run_parameters(spec, _base_params(spec, env))


def _check_vd_mode(config: Any, sweep: dict[str, tuple[Any, ...]]) -> None:
    """Refuses a run whose ``vd_mode=potential`` shortcut would move nothing.

    The shortcut moves the per-step weight ``vd`` to ``vd_potential``: with ``vd``
    0 (the defaults pay R per metre) it would train the defaults under another name,
    and a swept ``vd`` lands on the traced weights after it has run. Checked where a
    run is asked for, not in EnvConfig: a folder trained when ``vd`` was 5 by default
    still loads (its recorded ``vd`` is pinned after its overrides are read).
    """
    if config.vd_mode != "potential":
        return
    if float(config.weights.vd) == 0.0:
        raise ValueError(
            "vd_mode=potential moves the per-step weight vd to vd_potential, but "
            "vd is 0 (the defaults pay R per metre, vd_progress): give it a weight "
            "(--env vd_mode=potential --env vd=5 --env vd_progress=0) or set "
            "--env vd_potential=W directly"
        )
    if "vd" in sweep:
        raise ValueError(
            "--sweep vd with vd_mode=potential would sweep the per-step weight the "
            "shortcut has moved away: sweep vd_potential instead"
        )


def _base_params(spec: SweepSpec, env: Any) -> Any:
    """The env's parameters with the folder's fuzzy spec in place of the default
    system of its kind."""
    if spec.fuzzy_spec is None:
        return env.params
    from fars_jax.fuzzy.spec import system_from_spec
    from fars_jax.fuzzy.system import MamdaniSystem

    try:
        system = system_from_spec(spec.fuzzy_spec)
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"invalid fuzzy spec: {err}") from err
    kind = "mamdani" if isinstance(system, MamdaniSystem) else "sugeno"
    return env.params.replace(**{kind: system})


def racing_trainer(spec: SweepSpec, scenario: str | None = None) -> Trainer:
    """The Trainer of ``spec``'s racing env (auto-reset), built on ``scenario``'s
    model (default the folder's scenario)."""
    from fars_jax.env import AutoReset, make

    env = make(scenario or spec.scenario, spec.rewards[0], **spec.env_overrides)
    return Trainer(spec.train, env, train_wrapper=AutoReset)


def build(spec: SweepSpec, env: Any | None = None) -> tuple[Trainer, tuple]:
    """Trainer and the stacked per-run inputs of ``Trainer.init_runs``: keys (R, 2),
    reward indices (R,), EnvParams and PPOHyper (leading R axis).

    ``env`` replaces the racing env of ``spec.scenario`` (tests pass a probe env,
    which resets itself and has no EnvParams).
    """
    from fars_jax.env import REWARDS

    if env is None:
        trainer = racing_trainer(spec)
        base = _base_params(spec, trainer.env)
    else:
        trainer = Trainer(spec.train, env)
        base = getattr(env, "params", None)
    runs = spec.runs
    keys = jnp.stack([jax.random.PRNGKey(r["seed"]) for r in runs])
    indices = jnp.asarray([REWARDS.index(r["reward"]) for r in runs], jnp.int32)
    env_params, hypers = run_parameters(spec, base)

    def stack(items):
        if items[0] is None:
            return None
        return jax.tree.map(lambda *x: jnp.stack(x), *items)

    return trainer, (keys, indices, stack(env_params), stack(hypers))


def added_since(inputs: tuple) -> dict[str, Any]:
    """The run-state leaves that checkpoints written before them lack, with their
    values for these runs (``inputs``: `build`'s): each run's `TrackParams`
    (``RunState.env_params.track``, added 2026-12-16), from its scenario, the
    value statistics (``RunState.value_stats``, added 2026-12-17), empty: those
    runs trained with raw values, and the fuzzy distance floor
    (``RewardWeights.vd_floor``, added 2026-12-24), the run's (0: as they
    trained)."""
    from fars_jax.ppo.checkpoint import flat_leaves
    from fars_jax.ppo.value_norm import init_value_stats

    runs = inputs[0].shape[0]
    empty = jax.tree.map(lambda x: jnp.stack([x] * runs), init_value_stats())
    added = flat_leaves(empty, prefix=".value_stats")
    env_params = inputs[2]
    if env_params is not None:  # None: an env without EnvParams (the probe)
        added.update(flat_leaves(env_params.track, prefix=".env_params.track"))
        floor = env_params.weights.vd_floor  # one leaf: its key is the prefix
        added.update(flat_leaves(floor, prefix=".env_params.weights.vd_floor"))
    return added


POLICY_WEIGHTS: tuple[str, ...] = ("last", "average")
"""Which policy weights a loaded run flies (`load_run`; ``fars-eval`` and
``fars-export --weights``): the last iterate's, or their moving average over the
last iterations (`PPOConfig.policy_average`, `Trainer.with_average_policy`). Not
named, a folder flies its trained policy (`resolve_weights`)."""


def resolve_weights(spec: SweepSpec, weights: str | None = None) -> str:
    """``weights``, or where None the folder's trained policy: "average" where its
    runs kept one (``policy_average`` set), else "last".

    Raises:
        ValueError: ``weights`` not one of `POLICY_WEIGHTS`, or "average" of runs
        that kept none.
    """
    if weights is None:
        return "last" if spec.train.policy_average is None else "average"
    if weights not in POLICY_WEIGHTS:
        raise ValueError(
            f"unknown policy weights {weights!r}; valid: {', '.join(POLICY_WEIGHTS)}"
        )
    if weights == "average" and spec.train.policy_average is None:
        raise ValueError(
            "these runs kept no average of their policies' weights (policy_average "
            "is none in their config.json): score their last weights, or train "
            "with --set policy_average=DECAY (e.g. 0.95)"
        )
    return weights


@dataclasses.dataclass
class LoadedRun:
    spec: SweepSpec
    trainer: Trainer
    states: RunState  # stacked over runs
    iteration: int
    weights: str  # which policy weights ``states`` fly (`POLICY_WEIGHTS`)


def load_run(
    run_dir: Path,
    iteration: int | None = None,
    env: Any | None = None,
    weights: str | None = None,
) -> LoadedRun:
    """Load a fars-train folder's config and (latest) checkpoint; its states fly
    ``weights`` (`resolve_weights`: None is the trained policy, the average where
    the runs kept one). What continues training needs ``weights="last"``.

    Raises:
        ValueError: bad ``weights`` (checked before the checkpoint is read).
        CheckpointError: no usable config or checkpoint.
    """
    spec = SweepSpec.from_dict(read_json(run_dir / CONFIG_FILE))
    try:
        weights = resolve_weights(spec, weights)
    except ValueError as err:
        raise ValueError(f"{run_dir}: {err}") from None
    trainer, inputs = build(spec, env)
    abstract = jax.eval_shape(trainer.init_runs, *inputs)
    states, meta = Checkpoints(run_dir / "checkpoints").restore(
        abstract, iteration, added_since(inputs)
    )
    if weights == "average":
        states = trainer.with_average_policy(states)
    return LoadedRun(spec, trainer, states, int(meta["iteration"]), weights)


_SHAPES = "it fixes the run state's shapes"
BRANCH_FIXED: dict[str, str] = {
    "num_envs": _SHAPES,
    "policy_hidden": _SHAPES,
    "value_hidden": _SHAPES,
    "activation": _SHAPES,
    "policy_distribution": _SHAPES,
    "value_normalization": "the critic was trained in the other units",
}
"""PPOConfig fields a branch must keep, with the reason."""


def branch_folder(
    source: Path, iteration: int | None, spec: SweepSpec, out: Path
) -> int:
    """Start folder ``out`` from ``source``'s checkpoint under ``spec``: every run of
    ``spec`` continues the source run with the same reward, seed and source variant
    (parameters, optimiser, normaliser, episodes in flight, lr, key, iteration) with
    ``spec``'s env parameters and PPO scalars. ``spec.sweep`` may add fields to the
    source's (each source run then continues under each new variant) or keep some
    values of a source field (only those runs continue). Writes
    ``config.json`` (with ``branched_from``) and the checkpoint at the source's
    iteration, then returns that iteration; ``train_folder(spec, out, resume=True)``
    continues it.

    Raises:
        CheckpointError: no usable checkpoint in ``source``.
        ValueError: ``spec`` changes a field a branch keeps (`BRANCH_FIXED`), the
        scenario, or a run that has no source run.
    """
    loaded = load_run(source, iteration, weights="last")  # the weights training moves
    old = loaded.spec
    for name, reason in BRANCH_FIXED.items():
        a, b = getattr(old.train, name), getattr(spec.train, name)
        if a != b:
            raise ValueError(
                f"--from: {name} is {a!r} in {source} and cannot change in a branch "
                f"({reason}), got {b!r}"
            )
    if spec.scenario != old.scenario:
        raise ValueError(
            f"--from: the scenario is {old.scenario!r} in {source}; a branch keeps it"
        )
    if loaded.iteration >= spec.train.iterations:
        raise ValueError(
            f"--from: {source} is at iteration {loaded.iteration}; pass --iterations "
            f"above it (got {spec.train.iterations})"
        )

    def key(run: dict[str, Any]) -> tuple:
        values = run.get("sweep", {})
        return (run["reward"], run["seed"], tuple(values.get(k) for k in old.sweep))

    source_index = {key(r): i for i, r in enumerate(old.runs)}
    mapping = []
    for run in spec.runs:
        if key(run) not in source_index:
            names = ", ".join(f"{r['reward']}/seed{r['seed']}" for r in old.runs)
            raise ValueError(
                f"--from: run {run['reward']}/seed{run['seed']} has no run in {source}"
                f" (its runs: {names})"
            )
        mapping.append(source_index[key(run)])
    _, (_, _, env_params, hyper) = build(spec)
    index = jnp.asarray(mapping)
    states = jax.tree.map(lambda x: x[index], loaded.states)
    states = states.replace(env_params=env_params, hyper=hyper)
    if spec.train.policy_average is None:
        states = states.replace(average_policy=None)
    elif states.average_policy is None:  # the branch starts the average here
        states = states.replace(average_policy=states.params.policy)
    config = {
        **spec.to_dict(),
        "branched_from": {
            "dir": str(source),
            "iteration": loaded.iteration,
            "runs": mapping,
        },
    }
    out.mkdir(parents=True)
    ckpts = Checkpoints(out / "checkpoints")
    try:
        ckpts.save(loaded.iteration, states, _meta(spec, loaded.iteration))
    finally:
        ckpts.close()
    (out / CONFIG_FILE).write_text(json.dumps(config, indent=2) + "\n")
    return loaded.iteration


class _GracefulInterrupt:
    """First Ctrl-C: finish the chunk, save, exit. Second Ctrl-C: abort at once.

    The second press is the default SIGINT action (the process ends by the signal,
    exit status 130 in a shell), not a Python handler: a handler runs only when the
    main thread returns to Python, so during an XLA compile (up to minutes) it would
    wait, and a KeyboardInterrupt raised in the middle of JAX's dispatch left the
    runtime in a state that segfaulted at interpreter exit. Checkpoints are written
    to a temporary folder and renamed, so the folder stays resumable (checkpoint 0
    is written before the first compile).
    """

    def __init__(self) -> None:
        self.requested = False

    def __enter__(self) -> _GracefulInterrupt:
        self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.requested = True
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        print(
            "\ninterrupt: finishing this chunk, then saving a checkpoint "
            "(Ctrl-C again to abort at once; the last checkpoint is kept)",
            file=sys.stderr,
            flush=True,
        )

    def __exit__(self, *exc) -> None:
        signal.signal(signal.SIGINT, self._previous)


def _json_value(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


class MetricsLog:
    """metrics.jsonl + TensorBoard, one record per (iteration, run).

    ``write`` returns once metrics.jsonl has the chunk; its TensorBoard scalars (a
    45-run chunk is 15,000 ``add_scalar`` calls, seconds of host time, 98% of the
    log's cost) go to a worker thread of their own, in order, and only ``close``
    waits for them. So a checkpoint, which must not get ahead of metrics.jsonl (a
    resume trims the file to it), waits for the file alone; a failed TensorBoard
    write raises at ``close``.
    """

    def __init__(self, run_dir: Path, spec: SweepSpec, resume_from: int):
        self.path = run_dir / METRICS_FILE
        self.spec = spec
        if self.path.exists():  # drop records newer than the checkpoint we resume from
            kept = []
            lines = self.path.read_text().splitlines()
            for n, line in enumerate(lines, 1):
                try:
                    record = json.loads(line) if line.strip() else None
                except json.JSONDecodeError as err:
                    if n == len(lines):  # a write cut short: drop it
                        break
                    raise CheckpointError(
                        f"{self.path} line {n} is not valid JSON ({err.msg}); "
                        "repair or delete that line, then --resume again"
                    ) from err
                if record is not None and record.get("iteration", 0) <= resume_from:
                    kept.append(line)
            self.path.write_text("".join(line + "\n" for line in kept))
        self._file = self.path.open("a")
        try:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(run_dir / "tb"))
        except ImportError:  # optional at runtime; declared as a dependency
            self._tb = None
        self._tb_pool = ThreadPoolExecutor(1, thread_name_prefix="tensorboard")
        self._tb_writes: list[Future] = []

    def write(
        self, first_iteration: int, metrics: dict[str, np.ndarray], steps_per_s: float
    ) -> None:
        """``metrics[key]`` has shape (R runs, K iterations)."""
        cfg = self.spec.train
        num_iters = next(iter(metrics.values())).shape[1]
        scalars: list[tuple[str, float, int]] = []  # (tag, value, iteration)
        for j in range(num_iters):
            iteration = first_iteration + j + 1
            for r, run in enumerate(self.spec.runs):
                record: dict[str, Any] = {
                    "iteration": iteration,
                    "env_steps": iteration * cfg.env_steps_per_iteration,
                    "seed": run["seed"],
                    "reward": run["reward"],
                }
                if "variant" in run:
                    record["variant"] = run["variant"]
                for key, value in metrics.items():
                    if key in ("finite",):
                        continue
                    name = LOGGED_AS.get(key, key)
                    record[name] = _json_value(float(value[r, j]))
                record["env_steps_per_s"] = steps_per_s
                self._file.write(json.dumps(record) + "\n")
                if self._tb is not None:
                    tag = f"{run['reward']}/{_variant_tag(run)}seed{run['seed']}"
                    scalars += [
                        (f"{tag}/{name}", value, iteration)
                        for name, value in record.items()
                        if isinstance(value, float)
                    ]
        self._file.flush()
        if scalars:
            self._tb_writes.append(self._tb_pool.submit(self._write_tb, scalars))

    def _write_tb(self, scalars: list[tuple[str, float, int]]) -> None:
        for tag, value, iteration in scalars:
            self._tb.add_scalar(tag, value, iteration)

    def close(self) -> None:
        """Closes metrics.jsonl, then waits for the TensorBoard writes (re-raising
        the first that failed)."""
        self._file.close()
        self._tb_pool.shutdown(wait=True)
        if self._tb is not None:
            self._tb.close()
        for w in self._tb_writes:
            w.result()


class InBackground:
    """A log whose writes run in order on one worker thread.

    A sweep's chunk of rows is host work (and `MetricsLog` hands its TensorBoard
    scalars on to a thread of their own): on the loop's thread it would idle the
    device. Here it overlaps the next chunk, which the loop has already dispatched
    and waits for with the GIL released.
    At most one write is pending; a failed write raises at the next ``write``,
    ``flush`` or ``close``.
    """

    def __init__(self, log: Any) -> None:
        self._log = log
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="metrics-log")
        self._pending: Future | None = None

    def write(self, *args) -> None:
        self.flush()
        self._pending = self._pool.submit(self._log.write, *args)

    def flush(self) -> None:
        """Waits for the pending write (re-raising its error)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self._pool.shutdown(wait=True)
            self._log.close()


def _variant_tag(run: dict[str, Any]) -> str:
    return f"v{run['variant']}/" if "variant" in run else ""


class _Nowhere:
    """The checkpoints and log of a process other than 0 (``jax.distributed``): it
    writes nothing; process 0 writes every run's."""

    def save(self, *args) -> None:
        pass

    def write(self, *args) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def _first_nonfinite(metrics: dict[str, np.ndarray]) -> tuple[int, int] | None:
    bad = np.argwhere(metrics["finite"] < 0.5)
    if bad.size == 0:
        return None
    first = bad[np.argmin(bad[:, 1])]  # rows are (run, iteration)
    return int(first[1]), int(first[0])


def _progress(total: int, initial: int):
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="it",
        dynamic_ncols=True,
        desc="train",
        file=sys.stderr,
    )


def train_folder(
    spec: SweepSpec,
    run_dir: Path,
    resume: bool = False,
    progress: bool = True,
    env: Any | None = None,
    on_chunk: Callable[[int], None] | None = None,
    devices: int = 1,
    shard: str = "runs",
) -> dict[str, Any]:
    """Train (or resume) every run of ``spec`` in ``run_dir``. Returns timings.

    ``env`` overrides the scenario's env (see ``build``); ``on_chunk(iteration)`` is
    called after each chunk is logged (tests use it to interrupt at a known point);
    ``devices`` > 1 spreads the runs over that many local devices
    (`fars_jax.ppo.devices`; checkpoints and logs hold the real runs only), or with
    ``shard="envs"`` every run's envs (`fars_jax.ppo.shard_envs`; checkpoints hold
    the unsharded layout; ``spec.train.env_shards`` must be a multiple of devices).

    Raises:
        ValueError: ``shard="envs"`` that cannot split ``spec.train`` over
        ``devices`` (before anything is written).
        CheckpointError: on resume, a missing/corrupt/mismatched checkpoint.
        RunFailedError: a non-finite loss or parameter (last good checkpoint kept).
    """
    cfg = spec.train
    from fars_jax.ppo import shard_envs

    if shard not in shard_envs.SHARD_MODES:
        modes = shard_envs.SHARD_MODES
        raise ValueError(f"shard must be one of {modes}, got {shard!r}")
    if shard == "envs":
        shard_envs.check_env_shards(cfg, devices)
    num_runs = len(spec.runs)
    share = Share.here(num_runs)  # jax.distributed: this process's runs; else all
    progress = progress and share.leader
    if share.leader:  # the only process that touches the folder
        run_dir.mkdir(parents=True, exist_ok=True)
    trainer, inputs = build(spec, env)
    ckpts = Checkpoints(run_dir / "checkpoints") if share.leader else _Nowhere()
    t_start = time.perf_counter()
    checkpoint_s = 0.0
    if resume:
        abstract = jax.eval_shape(trainer.init_runs, *inputs)

        def restore():
            saved = SweepSpec.from_dict(read_json(run_dir / CONFIG_FILE))
            _check_same(saved, spec)
            states, meta = ckpts.restore(abstract, added=added_since(inputs))
            return states, int(meta["iteration"])

        states, start = share.decide("restore", restore)
        states = share.local(share.from_leader(states, abstract))
    else:
        states = jax.block_until_ready(trainer.init_runs(*share.local(inputs)))
        start = 0
        t0 = time.perf_counter()
        ckpts.save(0, share.gather(states), _meta(spec, 0))
        checkpoint_s += time.perf_counter() - t0
    own_runs = share.size  # this process's runs (num_runs on one process)
    if devices > 1 and shard == "envs":  # saved states gather to the normal layout
        mesh = shard_envs.envs_mesh(devices)
        states = shard_envs.shard_states(states, mesh)
        run_chunk = shard_envs.sharded_chunk(trainer, mesh)

        def saved(x):
            return x
    elif devices > 1:  # pad to whole devices and shard; the padding never leaves here
        from fars_jax.ppo import devices as dev

        states, mesh = dev.spread_runs(states, devices)
        run_chunk = dev.sharded_chunk(trainer.chunk, mesh)

        def saved(x):
            return dev.unpad_runs(x, own_runs)
    else:
        run_chunk = trainer.run_chunk

        def saved(x):
            return x

    setup_s = time.perf_counter() - t_start - checkpoint_s
    log = _Nowhere()
    if share.leader:  # the only process that writes the folder
        log = InBackground(MetricsLog(run_dir, spec, start))  # may refuse: first
        config = {**spec.to_dict(), "shard": shard}  # this segment's placement
        if resume:
            old = read_json(run_dir / CONFIG_FILE)
            if "branched_from" in old:
                config["branched_from"] = old["branched_from"]
        (run_dir / CONFIG_FILE).write_text(json.dumps(config, indent=2) + "\n")

    steps_per_iter = num_runs * cfg.env_steps_per_iteration
    compiled: dict[int, Any] = {}
    compile_s = 0.0
    train_s = 0.0
    log_s = 0.0
    last_saved = start
    bar = None  # made after the first compilation, so its estimate excludes it
    it = start
    try:
        with _GracefulInterrupt() as interrupt:
            while it < cfg.iterations:
                k = min(cfg.chunk_iterations, cfg.iterations - it)
                if k not in compiled:
                    if not compiled and share.leader:
                        print(
                            f"compiling the training program ({num_runs} run(s), "
                            f"{k} iterations a chunk; about a minute on a CPU)...",
                            file=sys.stderr,
                            flush=True,
                        )
                    t0 = time.perf_counter()
                    compiled[k] = run_chunk.lower(states, k).compile()
                    compile_s += time.perf_counter() - t0
                if progress and bar is None:
                    bar = _progress(cfg.iterations, it)
                t0 = time.perf_counter()
                new_states, metrics = compiled[k](states)
                metrics = {m: v[:own_runs] for m, v in jax.device_get(metrics).items()}
                metrics = share.gather(metrics)  # every run's, on every process
                dt = time.perf_counter() - t0
                train_s += dt
                bad = _first_nonfinite(metrics)
                if bad is not None:
                    j, r = bad
                    run = spec.runs[r]
                    raise RunFailedError(
                        f"non-finite loss or parameters at iteration {it + j + 1} "
                        f"(run reward={run['reward']} seed={run['seed']}); the last "
                        f"good checkpoint (iteration {last_saved}) is kept in "
                        f"{run_dir / 'checkpoints'}"
                    )
                states = new_states
                steps_per_s = steps_per_iter * k / dt
                t0 = time.perf_counter()
                log.write(it, metrics, steps_per_s)
                log_s += time.perf_counter() - t0
                it += k
                if on_chunk is not None:
                    on_chunk(it)
                if bar is not None:
                    bar.update(k)
                    bar.set_postfix(_postfix(metrics, steps_per_s), refresh=False)
                elif share.leader:  # logs and CI: one plain line per chunk
                    fields = " ".join(
                        f"{k_}={v}" for k_, v in _postfix(metrics, steps_per_s).items()
                    )
                    print(f"iteration {it}/{cfg.iterations} {fields}", file=sys.stderr)
                due = it - last_saved >= cfg.checkpoint_every or it == cfg.iterations
                stop = share.any(interrupt.requested)  # a Ctrl-C on any process
                if due or stop:
                    t0 = time.perf_counter()
                    log.flush()  # a checkpoint never gets ahead of metrics.jsonl
                    log_s += time.perf_counter() - t0
                    t0 = time.perf_counter()
                    ckpts.save(it, share.gather(saved(states)), _meta(spec, it))
                    checkpoint_s += time.perf_counter() - t0
                    last_saved = it
                if stop:
                    raise KeyboardInterrupt
    finally:
        if bar is not None:
            bar.close()
        t0 = time.perf_counter()
        try:
            log.close()  # waits for the last write; raises a failed one
        finally:
            log_s += time.perf_counter() - t0
            ckpts.close()
        # Also after Ctrl-C or a failure: the figures of the part that ran are kept
        # (a resumed run overwrites them with its own segment's).
        timings = {
            "iterations": it - start,
            "first_iteration": start,
            "finished": it >= cfg.iterations,
            "compile_s": compile_s,
            "train_s": train_s,
            # where the rest of wall_s goes: building (or restoring) the run states,
            # checkpoint writes, and the loop's waits on the metrics.jsonl writes
            # (InBackground: they overlap the next chunk) and, at the end, on the
            # TensorBoard writes (MetricsLog: their own thread)
            "setup_s": setup_s,
            "checkpoint_s": checkpoint_s,
            "log_s": log_s,
            "wall_s": time.perf_counter() - t_start,
            "env_steps_per_s": steps_per_iter * (it - start) / max(train_s, 1e-9),
            "runs": num_runs,
            "devices": devices,  # per process
            "processes": share.processes,
            "shard": shard,
            "backend": jax.default_backend(),
            "device": str(jax.devices()[0].device_kind),
            # compile_s may be a cache load (fars_jax.compile_cache); None: no cache
            "compile_cache": jax.config.jax_compilation_cache_dir or None,
        }
        # One entry per segment (a resumed run adds one): the top level is the
        # newest segment's, "segments" all of them.
        path = run_dir / "timings.json"
        earlier = []
        if resume and share.leader and path.exists():
            try:
                old = json.loads(path.read_text())
                earlier = old.get("segments", [old])
            except (json.JSONDecodeError, AttributeError):
                earlier = []
        timings["segments"] = [*earlier, dict(timings)]
        if share.leader:
            path.write_text(json.dumps(timings, indent=2) + "\n")
    return timings


def _postfix(metrics: dict[str, np.ndarray], steps_per_s: float) -> dict[str, str]:
    def last(key: str) -> str:
        if key not in metrics:
            return "-"
        v = metrics[key][:, -1]
        v = v[np.isfinite(v)]
        return f"{v.mean():.2f}" if v.size else "-"

    return {
        "steps/s": f"{steps_per_s:,.0f}",
        "gates": last("gates_passed"),
        "success": last("success"),
    }


def _meta(spec: SweepSpec, iteration: int) -> dict[str, Any]:
    return {"iteration": iteration, "config": spec.to_dict()}


def _check_same(saved: SweepSpec, requested: SweepSpec) -> None:
    """Resuming may extend ``iterations``; anything else must match the folder."""
    a = dataclasses.replace(saved.train, iterations=requested.train.iterations)
    diffs: list[str] = []
    if saved.scenario != requested.scenario:
        diffs.append(f"scenario {saved.scenario!r} vs {requested.scenario!r}")
    if saved.runs != requested.runs:
        diffs.append(f"runs {saved.runs} vs {requested.runs}")
    if a != requested.train:
        for f in dataclasses.fields(PPOConfig):
            x, y = getattr(a, f.name), getattr(requested.train, f.name)
            if x != y:
                diffs.append(f"{f.name} {x!r} vs {y!r}")
    if saved.env_overrides != requested.env_overrides:
        diffs.append(f"env {saved.env_overrides} vs {requested.env_overrides}")
    if saved.fuzzy_spec != requested.fuzzy_spec:
        diffs.append("fuzzy spec differs")
    if diffs:
        raise CheckpointError(
            "the folder was trained with a different configuration (saved vs "
            "requested): " + "; ".join(diffs)
        )


def parse_sweep(items: Sequence[str]) -> dict[str, tuple[Any, ...]]:
    """``["field=v1,v2", ...]`` (``--sweep``) -> {field: values}: numbers as floats,
    ``rules`` and ``scenario`` values as names; fields checked against
    `sweepable_fields`.

    Raises:
        ValueError: an item without ``=``, an unknown or repeated field, an empty
        or duplicated value list, a value that is not a number.
    """
    from fars_jax.env.params import TRACK_FIELD
    from fars_jax.env.scenarios import SCENARIOS

    valid = sweepable_fields()
    out: dict[str, tuple[Any, ...]] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise ValueError(f"--sweep {item!r}: expected FIELD=V1,V2[,...]")
        if name not in valid and not name.startswith("mf."):
            raise ValueError(
                f"--sweep {name!r} is not a traced field; sweepable: {', '.join(valid)}"
            )
        if name in out:
            raise ValueError(f"--sweep {name} given twice")
        if name == TRACK_FIELD:
            out[name] = parse_list(text, str, f"sweep {name}", tuple(SCENARIOS))
            continue
        kind = str if name == "rules" else float
        out[name] = parse_list(text, kind, f"sweep {name}")
    return out


def parse_skip_variants(
    items: Sequence[str], sweep: dict[str, tuple[Any, ...]]
) -> tuple[dict[str, Any], ...]:
    """``["f1=v,f2=w", ...]`` (``--skip-variant``) -> ({f1: v, f2: w}, ...): the
    variants of ``sweep``'s cross product to leave out, each value one of its
    field's swept values (parsed as `parse_sweep` parses them).

    Raises:
        ValueError: an item that is not FIELD=VALUE pairs, a field not swept or
        given twice in an item, a value the sweep does not hold, or items that leave
        no variant.
    """
    out = []
    for item in items:
        skip: dict[str, Any] = {}
        for pair in (t.strip() for t in item.split(",") if t.strip()):
            name, sep, text = (x.strip() for x in pair.partition("="))
            if not sep or not text:
                raise ValueError(
                    f"--skip-variant {item!r}: expected FIELD=VALUE[,FIELD=VALUE...]"
                )
            if name not in sweep:
                raise ValueError(
                    f"--skip-variant {item!r}: {name} is not swept (swept: "
                    f"{', '.join(sweep) or 'nothing; give --sweep first'})"
                )
            if name in skip:
                raise ValueError(f"--skip-variant {item!r}: {name} given twice")
            kind = type(sweep[name][0])
            (value,) = parse_list(text, kind, f"skip-variant {name}")
            if value not in sweep[name]:
                have = ",".join(map(str, sweep[name]))
                raise ValueError(
                    f"--skip-variant {item!r}: {name}={text} is not among its swept "
                    f"values ({have})"
                )
            skip[name] = value
        if not skip:
            raise ValueError(f"--skip-variant {item!r}: expected FIELD=VALUE pairs")
        out.append(skip)
    if out and not sweep_variants(sweep, out):
        raise ValueError("--skip-variant leaves no variant of the sweep to train")
    return tuple(out)


def parse_list(text: str, kind: type, name: str, valid: Sequence | None = None):
    """Parse 'a,b,c' into a tuple, checking choices; ValueError names valid ones."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError(f"--{name} is empty")
    try:
        values = tuple(kind(t) for t in items)
    except ValueError as err:
        raise ValueError(f"--{name}: {err}") from err
    if valid is not None:
        unknown = [v for v in values if v not in valid]
        if unknown:
            raise ValueError(
                f"--{name}: unknown {', '.join(map(str, unknown))}; "
                f"valid: {', '.join(map(str, valid))}"
            )
    if len(set(values)) != len(values):
        raise ValueError(f"--{name} has duplicates: {text}")
    return values
