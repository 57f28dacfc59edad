"""The paper's protocol end to end: train, evaluate, then the figures and the table.

    python -m experiments.paper                    # the full study (GPU)
    python -m experiments.paper --scenarios easy --seeds 5 --iterations 50  # a look
    # (an ablation: any PPOConfig field, in its own results folder)
    python -m experiments.paper --set normalize_observations=false --results R

For each scenario, ONE ``fars-train`` call trains every (formulation, seed) pair as one
vmapped program into ``RESULTS/<scenario>``, then ``fars-eval RESULTS/<scenario>
--episodes E`` evaluates each run; the figures stage then draws, for every scenario that
has artifacts, the training curves, the per-gate success and the trajectories of the
best run, then for all evaluated runs the paper's claim per run
(``figures/speed_and_spread.png``: the iteration at which half the training episodes
finish and the final-gate success, one dot per seed), and writes the table
(``RESULTS/table.md``, ``RESULTS/table.json``) and what each run did
(``RESULTS/runs.md``, ``RESULTS/runs.json``: evaluation, training milestones and an
outcome label, races / parked / crashes / partial, :mod:`experiments.run_outcomes`).

With ``--one-program`` every scenario's runs are ONE ``fars-train`` program instead
(``--sweep scenario=easy,medium,hard``, the scenario the outermost variant) into
``RESULTS/study``, evaluated by one ``fars-eval``; the figures and tables split it back
by scenario (`experiments.figures.read_study`), so they read as with one folder per
scenario. Scenarios of different gate sizes share a program only with the closed-form
contact test (``contacts=analytic``, the env's default), not with ``--env
contacts=mjx``.

Work whose output exists is skipped, so an interrupted study is continued by running the
same command again:

- train: ``RESULTS/<scenario>/train.done`` exists (written after ``fars-train`` exits
  0, holding the command). A folder without it is an interrupted run: it is resumed
  with ``--resume`` when it has checkpoints, else moved aside to
  ``<scenario>.incomplete-<time>`` and trained afresh. A finished run trained with
  other seeds, formulations, iterations, preset or env count than those asked for is
  an error (exit 2): use another ``--results`` or remove the folder. ``--set`` and
  ``--env`` items (passed to fars-train) count as settings; a resumed run keeps its own.
- eval: ``RESULTS/<scenario>/eval.json`` exists (with ``--policies mode,mean,sample``
  also ``eval_mean.json`` and ``eval_sample.json``, columns of the table: the runs
  flown with their mean action and with sampled actions, both in one ``fars-eval
  --policy mean,sample`` call after the mode's).
- trajectories: ``RESULTS/<scenario>/trajectories.npz`` exists (the figure is redrawn
  from it; delete it to fly the policy again). Curves, per-gate plots and the table are
  cheap and always redrawn.

``RESULTS/timings.json`` holds the wall seconds of each stage of each scenario
(``{"easy": {"train": s, "eval": s, "figures": s}, ...}``), plus, where the CLIs report
them, ``train_compile`` / ``train_loop`` (from fars-train's ``timings.json``),
``eval_loop`` (``eval.json``'s ``wall_s``) and the ``device``; a skipped stage keeps
the values of the run that did it. ``train`` and ``eval`` run ``fars-train`` /
``fars-eval`` in a child process (JAX start-up and compilation included in their
time; the GPU is free again when the child exits).

Exit codes: 0 done; 2 bad arguments; 130 interrupted (Ctrl-C: fars-train saves a
checkpoint, and the same command continues); otherwise the failing stage's exit code
(1 for a figure that could not be drawn; the other figures are still drawn).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.paper_numbers import FORMULATIONS, PAPER_SEEDS, SCENARIOS

STAGES: tuple[str, ...] = ("train", "eval", "figures")
STUDY = "study"
"""The folder (and timings key) of a ``--one-program`` study."""
TRACK_FIELD = "scenario"
"""`fars_jax.options.TRACK_FIELD`, written out: importing fars_jax imports JAX and
MuJoCo, which this module (the parent of the fars-train children) does without."""

PRESETS: tuple[str, ...] = ("paper", "cpu")
TRAIN_DONE = "train.done"
NUM_TRACKS = 4
"""Tracks per trajectory figure."""
DPI = 150
"""Resolution of the saved PNGs."""

CliRunner = Callable[[Sequence[str]], int]
"""Runs a CLI with an argv list (no program name), returns its exit code."""

TrajectoriesFn = Callable[..., Mapping[str, Any]]
"""Signature of ``fars_jax.ppo.evaluate.trajectories``:
``(run_dir, run_index=0, num_tracks=4, seed=0) -> dict``."""


@dataclass(frozen=True)
class Protocol:
    """What to run; ``None`` leaves the choice to ``fars-train`` (its preset)."""

    scenarios: tuple[str, ...] = SCENARIOS
    seeds: tuple[int, ...] = PAPER_SEEDS
    rewards: tuple[str, ...] = FORMULATIONS
    iterations: int | None = None
    preset: str | None = None
    num_envs: int | None = None
    episodes: int = 5000
    results: Path = Path("results/paper")
    stages: tuple[str, ...] = STAGES
    overrides: tuple[str, ...] = ()
    """``fars-train --set FIELD=VALUE`` items (an ablation of the paper preset)."""
    env_overrides: tuple[str, ...] = ()
    """``fars-train --env FIELD=VALUE`` items (an ablation of the environment)."""
    devices: str | None = None
    """``fars-train --devices`` (spread the runs over local devices)."""
    shard: str | None = None
    """``fars-train --shard`` (what --devices splits: runs, or every run's envs)."""
    sweeps: tuple[str, ...] = ()
    """``fars-train --sweep FIELD=V1,V2`` items (variants; figures group by them)."""
    skip_variants: tuple[str, ...] = ()
    """``fars-train --skip-variant FIELD=V,...`` items (variants left out)."""
    one_program: bool = False
    """Train every scenario's runs as ONE fars-train program (``--sweep
    scenario=...``) into ``RESULTS/study``, evaluate them in one fars-eval."""
    policies: tuple[str, ...] = ("mode",)
    """``fars-eval --policy`` of each evaluation, the mode first (``eval.json``, the
    figures' and the table's); each other into ``eval_<policy>.json``, a column."""

    @property
    def units(self) -> tuple[str, ...]:
        """What the train and eval stages run, in order: each scenario, or `STUDY`."""
        return (STUDY,) if self.one_program else self.scenarios

    def run_dir(self, scenario: str) -> Path:
        """The ``fars-train --out`` folder of one scenario (or of `STUDY`)."""
        return self.results / scenario

    @property
    def figures_dir(self) -> Path:
        return self.results / "figures"

    def train_argv(self, scenario: str, resume: bool = False) -> list[str]:
        """``fars-train`` arguments for one scenario (all its runs in one program);
        ``resume``: continue the folder, whose config.json holds the ``--set`` items."""
        study = scenario == STUDY
        argv = [
            "--scenario",
            self.scenarios[0] if study else scenario,
            "--rewards",
            ",".join(self.rewards),
            "--seeds",
            ",".join(map(str, self.seeds)),
            "--out",
            str(self.run_dir(scenario)),
        ]
        if self.iterations is not None:
            argv += ["--iterations", str(self.iterations)]
        if self.preset is not None:
            argv += ["--preset", self.preset]
        if self.num_envs is not None:
            argv += ["--num-envs", str(self.num_envs)]
        if self.devices is not None:
            argv += ["--devices", self.devices]
        if self.shard is not None:
            argv += ["--shard", self.shard]
        if resume:
            return [*argv, "--resume"]
        for item in self.overrides:
            argv += ["--set", item]
        for item in self.env_overrides:
            argv += ["--env", item]
        if study:  # outermost variant: the runs of a scenario stay together
            argv += ["--sweep", f"{TRACK_FIELD}={','.join(self.scenarios)}"]
        for item in self.sweeps:
            argv += ["--sweep", item]
        for item in self.skip_variants:
            argv += ["--skip-variant", item]
        return argv

    def eval_argv(
        self, scenario: str, policies: Sequence[str] = ("mode",)
    ) -> list[str]:
        """``fars-eval`` arguments for one scenario and its evaluation policies (one
        call scores them all, one compiled program)."""
        argv = [str(self.run_dir(scenario)), "--episodes", str(self.episodes)]
        if tuple(policies) != ("mode",):
            argv += ["--policy", ",".join(policies)]
        return argv + (["--devices", self.devices] if self.devices else [])

    def train_request(self) -> dict[str, Any]:
        """The settings a finished training must match to be reused."""
        request: dict[str, Any] = {
            "seeds": list(self.seeds),
            "rewards": list(self.rewards),
            "iterations": self.iterations,
            "preset": self.preset,
            "num_envs": self.num_envs,
        }
        # absent when empty: train.done files from before --set / --env
        if self.overrides:
            request["set"] = list(self.overrides)
        if self.env_overrides:
            request["env"] = list(self.env_overrides)
        if self.sweeps:
            request["sweep"] = list(self.sweeps)
        if self.skip_variants:
            request["skip_variant"] = list(self.skip_variants)
        if self.one_program:
            request["scenarios"] = list(self.scenarios)
        return request


# --------------------------------------------------------------------------- arguments


def _choices(kind: str, valid: Sequence[str]) -> Callable[[str], tuple[str, ...]]:
    def parse(text: str) -> tuple[str, ...]:
        names = tuple(n.strip() for n in text.split(",") if n.strip())
        if not names:
            raise argparse.ArgumentTypeError(
                f"no {kind} given (valid: {', '.join(valid)})"
            )
        for n in names:
            if n not in valid:
                raise argparse.ArgumentTypeError(
                    f"unknown {kind} {n!r} (valid: {', '.join(valid)})"
                )
        if len(set(names)) != len(names):
            raise argparse.ArgumentTypeError(f"repeated {kind} in {text!r}")
        return names

    return parse


def _seeds(text: str) -> tuple[int, ...]:
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(
            "no seeds given (a comma-separated list of integers, e.g. 5,8,16,32,36)"
        )
    try:
        seeds = tuple(int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"seeds must be integers, e.g. 5,8,16,32,36 (got {text!r})"
        ) from None
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"repeated seed in {text!r}")
    if any(s < 0 for s in seeds):
        raise argparse.ArgumentTypeError(f"seeds must be >= 0 (got {text!r})")
    return seeds


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.paper",
        description=(
            "The FARS paper's protocol: per scenario one fars-train call for every "
            "(formulation, seed), fars-eval, then figures and the table. Stages whose "
            "outputs exist are skipped."
        ),
    )
    parser.add_argument(
        "--scenarios",
        type=_choices("scenario", SCENARIOS),
        default=SCENARIOS,
        help=f"comma-separated, from {','.join(SCENARIOS)} (default: all)",
    )
    parser.add_argument(
        "--seeds",
        type=_seeds,
        default=PAPER_SEEDS,
        help=f"comma-separated integers (default: {','.join(map(str, PAPER_SEEDS))})",
    )
    parser.add_argument(
        "--rewards",
        type=_choices("reward", FORMULATIONS),
        default=FORMULATIONS,
        help=f"comma-separated, from {','.join(FORMULATIONS)} (default: all)",
    )
    parser.add_argument(
        "--iterations",
        type=_positive,
        default=None,
        help="PPO iterations (default: the preset's; paper: 400)",
    )
    parser.add_argument(
        "--preset",
        choices=PRESETS,
        default=None,
        help="fars-train preset (default: fars-train's, paper on a GPU)",
    )
    parser.add_argument(
        "--num-envs",
        type=_positive,
        default=None,
        help="environments per run (default: the preset's)",
    )
    parser.add_argument(
        "--episodes",
        type=_positive,
        default=5000,
        help="evaluation episodes per run (default: 5000)",
    )
    parser.add_argument(
        "--results",
        type=Path,
        default=Path("results/paper"),
        help="results folder (default: results/paper)",
    )
    parser.add_argument(
        "--stages",
        type=_choices("stage", STAGES),
        default=STAGES,
        help=(
            f"comma-separated, from {','.join(STAGES)} (default: all); figures "
            "covers every scenario found under --results"
        ),
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="passed to fars-train --set (any PPOConfig field), repeatable; use "
        "another --results for an ablation",
    )
    parser.add_argument(
        "--sweep",
        dest="sweeps",
        action="append",
        default=[],
        metavar="FIELD=V1,V2",
        help="passed to fars-train --sweep (variants in one program); the figures and "
        "tables treat each formulation x variant as its own group",
    )
    parser.add_argument(
        "--skip-variant",
        dest="skip_variants",
        action="append",
        default=[],
        metavar="FIELD=V[,FIELD=V...]",
        help="passed to fars-train --skip-variant: leave out the swept variants with "
        "all of these values, repeatable",
    )
    parser.add_argument(
        "--devices",
        default=None,
        metavar="all|N",
        help="passed to fars-train --devices: spread each scenario's runs over N "
        "local devices",
    )
    parser.add_argument(
        "--shard",
        default=None,
        metavar="runs|envs",
        help="passed to fars-train --shard: what --devices splits (default: "
        "fars-train's, the runs)",
    )
    parser.add_argument(
        "--one-program",
        action="store_true",
        help="train every scenario's runs as ONE program (fars-train --sweep "
        f"scenario=...) into RESULTS/{STUDY} and evaluate them in one fars-eval; "
        "Hard with Easy or Medium needs the default contacts=analytic (not mjx)",
    )
    parser.add_argument(
        "--policies",
        type=lambda text: tuple(x.strip() for x in text.split(",") if x.strip()),
        default=("mode",),
        help="comma-separated fars-eval --policy values to evaluate each run with "
        "(mode, mean, sample); the mode is always evaluated (eval.json), each other "
        "into eval_<policy>.json and a column of the table (default: mode)",
    )
    parser.add_argument(
        "--env-preset",
        default=None,
        help="a named set of --env overrides applied first (fars-train "
        "--env-preset), e.g. paper-literal",
    )
    parser.add_argument(
        "--env",
        dest="env_overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="passed to fars-train --env (an EnvConfig field or reward weight, e.g. "
        "vd_speed=closing), repeatable",
    )
    return parser


def parse_args(argv: Sequence[str] | None = None) -> Protocol:
    """Parses the command line; bad input exits 2 naming the valid choices."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    from fars_jax.ppo.config import parse_overrides

    try:  # fail here, not in the first fars-train
        parse_overrides(ns.overrides)
        if ns.sweeps or ns.skip_variants:
            from fars_jax.ppo.run import parse_skip_variants, parse_sweep

            study = [f"{TRACK_FIELD}={','.join(ns.scenarios)}"] * ns.one_program
            parse_skip_variants(ns.skip_variants, parse_sweep(study + ns.sweeps))
        if ns.env_overrides or ns.env_preset:  # imports the env: only when asked
            from fars_jax.env.racing import env_preset_items, parse_env_overrides

            ns.env_overrides = env_preset_items(ns.env_preset) + ns.env_overrides
            parse_env_overrides(ns.env_overrides)
        if ns.one_program:
            _check_one_program(ns.scenarios, ns.env_overrides)
        from fars_jax.ppo.evaluate import EVAL_POLICIES, check_policy

        for policy in ns.policies:
            check_policy(policy)
        # the mode first, always: the figures and the table read eval.json
        ns.policies = tuple(x for x in EVAL_POLICIES if x in {"mode", *ns.policies})
        if ns.shard is not None:
            from fars_jax.ppo.shard_envs import SHARD_MODES

            if ns.shard not in SHARD_MODES:
                raise ValueError(
                    f"--shard {ns.shard!r}: valid: {', '.join(SHARD_MODES)}"
                )
    except ValueError as err:
        parser.error(str(err))
    return Protocol(
        scenarios=ns.scenarios,
        seeds=ns.seeds,
        rewards=ns.rewards,
        iterations=ns.iterations,
        preset=ns.preset,
        num_envs=ns.num_envs,
        episodes=ns.episodes,
        results=ns.results,
        stages=ns.stages,
        overrides=tuple(ns.overrides),
        env_overrides=tuple(ns.env_overrides),
        devices=ns.devices,
        shard=ns.shard,
        sweeps=tuple(ns.sweeps),
        skip_variants=tuple(ns.skip_variants),
        one_program=ns.one_program,
        policies=ns.policies,
    )


def _check_one_program(scenarios: Sequence[str], env_items: Sequence[str]) -> None:
    """fars-train's own check, before the first stage: one program mixing gate
    sizes needs analytic contacts (`fars_jax.env.racing.check_scenario_mix`)."""
    from fars_jax.env.racing import (
        check_scenario_mix,
        make_config,
        parse_env_overrides,
    )

    contacts = make_config(**parse_env_overrides(env_items)).contacts
    try:
        check_scenario_mix(scenarios, contacts)
    except ValueError as err:
        raise ValueError(f"--one-program with {','.join(scenarios)}: {err}") from None


# --------------------------------------------------------------------------- runners


def _subprocess_runner(entry: str, env: Mapping[str, str] | None = None) -> CliRunner:
    """Runs ``fars_jax.ppo.cli.<entry>`` (a console-script entry) in a child Python
    (``env``: its environment; None: this process's).

    On Ctrl-C the child (same process group) gets the SIGINT too; fars-train then saves
    a checkpoint and exits 130. So the first KeyboardInterrupt here waits for the child
    to finish (``subprocess.call`` would kill it mid-save); a second one kills it.
    """
    code = f"import sys; from fars_jax.ppo.cli import {entry}; sys.exit({entry}())"

    def run(argv: Sequence[str]) -> int:
        proc = subprocess.Popen(
            [sys.executable, "-c", code, *argv],
            env=None if env is None else dict(env),
        )
        try:
            return proc.wait()
        except KeyboardInterrupt:
            log("interrupted: waiting for the child to exit (Ctrl-C again kills it)")
            try:
                return proc.wait()
            except KeyboardInterrupt:
                proc.kill()
                proc.wait()
                raise

    return run


def _default_trajectories() -> TrajectoriesFn | str:
    """A ``fars_jax.ppo.evaluate.FolderTrajectories`` (each folder restored and its
    flight compiled once for all the stage's figures), or why it cannot be imported
    (with the compilation cache of fars-train's, so a redrawn figure loads its
    rollout)."""
    try:
        from fars_jax.compile_cache import CompileCacheError, enable_compile_cache
        from fars_jax.ppo.evaluate import FolderTrajectories
    except ImportError as err:
        return f"fars_jax.ppo.evaluate.trajectories is unavailable ({err})"
    try:
        enable_compile_cache()
    except CompileCacheError as err:  # the figure flies without the cache
        log(f"figures: no compilation cache ({err})")
    return FolderTrajectories()


class Flier:
    """The study's one trajectories function (``given``, else
    `_default_trajectories`), made when first asked for, so that a study that flies
    nothing imports nothing; shared by the figures stage and `FlightWarmer`."""

    def __init__(self, given: TrajectoriesFn | str | None = None):
        self._given = given
        self._made: TrajectoriesFn | str | None = None

    @property
    def starts_jax(self) -> bool:
        """Whether asking for it starts JAX here: the default, not yet made."""
        return self._given is None and self._made is None

    def __call__(self) -> TrajectoriesFn | str:
        if self._made is None:
            self._made = self._given or _default_trajectories()
        return self._made


class FlightWarmer:
    """Has the figures' trajectories function restore a trained folder and compile
    its flight on a thread while fars-eval evaluates it (``prepare``, which
    `fars_jax.ppo.evaluate.FolderTrajectories` has; a stand-in without it is left
    alone): the figures stage's first flight was most of its time, a compilation
    (docs/PERFORMANCE.md). A failed preparation is logged; the figure then flies
    as before."""

    def __init__(self, flier: Flier):
        self.flier = flier
        self._threads: list[threading.Thread] = []

    def start(self, folder: Path, scenarios: Sequence[str | None]) -> None:
        """Prepare ``folder``'s flight unless every figure of ``scenarios`` (None: a
        folder of one scenario) has its cached trajectories or nothing is trained."""
        if all(trajectory_cache(folder, s).exists() for s in scenarios):
            return
        if not _has_checkpoint(folder):
            return
        if self.flier.starts_jax:
            # this process's JAX then starts beside fars-eval, which takes JAX's
            # default share of GPU memory (75%): here it allocates what it uses (read
            # when JAX starts its backend, which nothing here has done before; the
            # children get the environment as it was given, `main`)
            os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
        prepare = getattr(self.flier(), "prepare", None)
        if prepare is None:
            return
        thread = threading.Thread(
            target=self._prepare, args=(prepare, folder), daemon=True
        )
        thread.start()
        self._threads.append(thread)

    @staticmethod
    def _prepare(prepare: Callable[..., None], folder: Path) -> None:
        start = time.perf_counter()
        try:
            prepare(str(folder), num_tracks=NUM_TRACKS, seed=0)
        except Exception as err:  # the figure flies as before
            log(f"figures: preparing the flight of {folder} failed: "
                f"{type(err).__name__}: {err}")  # fmt: skip
        else:
            log(f"figures: the flight of {folder} restored and compiled beside "
                f"fars-eval in {time.perf_counter() - start:.1f} s")  # fmt: skip

    def join(self) -> None:
        """Wait for every preparation (before the figures fly)."""
        for thread in self._threads:
            thread.join()


# --------------------------------------------------------------------------- helpers


def log(message: str) -> None:
    stamp = dt.datetime.now().strftime("%H:%M:%S")
    print(f"[paper {stamp}] {message}", flush=True)


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def write_json(path: Path, data: Any) -> None:
    """Writes JSON atomically (temporary file, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def write_table(
    out: Path,
    eval_by: Mapping[str, Mapping[str, Any]],
    metrics_by: Mapping[str, Sequence[Mapping[str, Any]]],
    policy_evals: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> str:
    """Writes the results table: ``out/table.md`` and ``out/table.json`` (its rows and
    the convergence rule); ``policy_evals``: the other evaluation policies' files by
    scenario (`experiments.figures.results_rows`). Returns the Markdown."""
    from experiments import figures as fg

    table = fg.results_table(eval_by, metrics_by, policy_evals)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table)
    write_json(
        out / "table.json",
        {
            "rows": fg.results_rows(eval_by, metrics_by, policy_evals),
            "convergence_rule": {
                "metric": "seed mean of gates_passed",
                "smoothing": "centred moving average",
                "half_window": fg.CONVERGENCE_HALF_WINDOW,
                "relative_tolerance": fg.CONVERGENCE_TOL,
                "definition": (
                    "first iteration from which the smoothed curve stays within "
                    "tolerance * final of its final smoothed value"
                ),
            },
        },
    )
    return table


def write_run_outcomes(out: Path, rows: Sequence[Mapping[str, Any]]) -> str:
    """Writes what each run did (``rows``: `experiments.run_outcomes.run_rows`) to
    ``out/runs.md`` and ``out/runs.json``; returns a one-line count of the outcomes
    per scenario."""
    from experiments import run_outcomes as ro

    out.mkdir(parents=True, exist_ok=True)
    (out / "runs.md").write_text(ro.outcomes_table(rows))
    write_json(out / "runs.json", {"runs": list(rows), "outcomes": list(ro.OUTCOMES)})
    return "; ".join(
        f"{scenario} {reward} " + ", ".join(f"{n} {o}" for o, n in counts.items() if n)
        for scenario, per in ro.outcome_counts(rows).items()
        for reward, counts in per.items()
    )


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text())


class Timings:
    """``RESULTS/timings.json``: seconds per stage per scenario, kept across runs."""

    def __init__(self, path: Path):
        self.path = path
        self.data: dict[str, dict[str, float]] = {}
        if path.exists():
            self.data = _read_json(path)

    def record(self, scenario: str, stage: str, value: float | str) -> None:
        if not isinstance(value, str):
            value = round(float(value), 3)
        self.data.setdefault(scenario, {})[stage] = value
        write_json(self.path, self.data)


def _has_checkpoint(run_dir: Path) -> bool:
    ckpt = run_dir / "checkpoints"
    return ckpt.is_dir() and any(ckpt.iterdir())


def best_run_index(
    eval_json: Mapping[str, Any], config: Mapping[str, Any] | None
) -> int:
    """Index (in the stacked runs of the checkpoint) of the best run by final-gate
    success. A row that knows its index (``run_index``: a part of a one-program
    study, `experiments.figures.read_study`) gives it; otherwise runs are matched on
    (seed, reward) against ``config.json``'s ``runs``; without it, ``eval.json``'s
    order is taken as the stacking order."""
    runs = eval_json["runs"]
    best = max(range(len(runs)), key=lambda i: runs[i]["final_gate_success"])
    if "run_index" in runs[best]:  # a part of a study's eval.json (read_study)
        return int(runs[best]["run_index"])
    if config and config.get("runs"):
        key = (int(runs[best]["seed"]), runs[best]["reward"])
        for i, run in enumerate(config["runs"]):
            if (int(run["seed"]), run["reward"]) == key:
                return i
    return best


# --------------------------------------------------------------------------- stages


def stage_train(p: Protocol, scenario: str, train: CliRunner, timings: Timings) -> int:
    run_dir = p.run_dir(scenario)
    done = run_dir / TRAIN_DONE
    if done.exists():
        recorded = _read_json(done).get("request")
        if recorded is not None and recorded != p.train_request():
            log(
                f"{scenario} train: {run_dir} was trained with {recorded}, not the "
                f"requested {p.train_request()}; use another --results or remove "
                f"{run_dir}"
            )
            return 2
        log(f"{scenario} train: done already ({done}), skipped")
        return 0
    argv = p.train_argv(scenario)
    if run_dir.exists():
        if _has_checkpoint(run_dir):
            log(f"{scenario} train: unfinished run in {run_dir}, resuming")
            argv = p.train_argv(scenario, resume=True)
        else:
            stale = run_dir.with_name(
                f"{run_dir.name}.incomplete-{dt.datetime.now():%Y%m%dT%H%M%S}"
            )
            log(f"{scenario} train: {run_dir} has no checkpoint, moved to {stale}")
            run_dir.rename(stale)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    log(f"{scenario} train: fars-train {' '.join(argv)}")
    start = time.perf_counter()
    rc = train(argv) or 0
    seconds = time.perf_counter() - start
    if rc != 0:
        log(f"{scenario} train: fars-train exited {rc} after {seconds:.1f} s")
        return rc
    timings.record(scenario, "train", seconds)
    inner = run_dir / "timings.json"  # fars-train's own: compile vs loop, device
    detail = _read_json(inner) if inner.exists() else {}
    for key, name in (("compile_s", "train_compile"), ("train_s", "train_loop")):
        if isinstance(detail.get(key), int | float):
            timings.record(scenario, name, detail[key])
    if detail.get("device"):
        timings.record(scenario, "device", str(detail["device"]))
    write_json(
        done,
        {
            "request": p.train_request(),
            "argv": argv,
            "seconds": round(seconds, 3),
            "finished": _now(),
            "fars_train_timings": detail,
        },
    )
    log(f"{scenario} train: done in {seconds:.1f} s")
    return 0


def stage_eval(
    p: Protocol, scenario: str, evaluate: CliRunner, timings: Timings
) -> int:
    """fars-eval of one scenario: the mode alone (``eval.json``, whose time is the
    table's), then every other policy of ``p.policies`` not yet evaluated, together
    in one fars-eval call; returns the first failing exit code, else 0."""
    rc = _evaluate_with(p, scenario, p.policies[:1], evaluate, timings)
    if rc or len(p.policies) == 1:
        return rc
    return _evaluate_with(p, scenario, p.policies[1:], evaluate, timings)


def _evaluate_with(
    p: Protocol,
    scenario: str,
    policies: Sequence[str],
    evaluate: CliRunner,
    timings: Timings,
) -> int:
    """One fars-eval call for those of ``policies`` whose file is missing (timings
    under ``eval`` for the mode, else ``eval_<policy>[+<policy>...]``)."""
    from fars_jax.ppo.evaluate import eval_file_name

    run_dir = p.run_dir(scenario)
    missing = []
    for policy in policies:
        out = run_dir / eval_file_name(policy)
        what = f"{scenario} eval" + ("" if policy == "mode" else f" --policy {policy}")
        if not out.exists():
            missing.append(policy)
            continue
        try:
            episodes = _read_json(out).get("episodes")
        except json.JSONDecodeError:
            log(f"{what}: {out} is not valid JSON (cut short?), evaluating again")
            out.unlink()
            missing.append(policy)
        else:
            note = "" if episodes == p.episodes else f" (with {episodes} episodes)"
            log(f"{what}: done already{note} ({out}), skipped")
    if not missing:
        return 0
    named = ",".join(missing)
    what = f"{scenario} eval" + ("" if missing == ["mode"] else f" --policy {named}")
    stage = "eval" if missing == ["mode"] else "eval_" + "+".join(missing)
    if not (run_dir / "config.json").exists():
        log(f"{what}: no trained run in {run_dir}; run the train stage first")
        return 1
    argv = p.eval_argv(scenario, missing)
    log(f"{what}: fars-eval {' '.join(argv)}")
    start = time.perf_counter()
    rc = evaluate(argv) or 0
    seconds = time.perf_counter() - start
    if rc != 0:
        log(f"{what}: fars-eval exited {rc} after {seconds:.1f} s")
        return rc
    outs = [run_dir / eval_file_name(policy) for policy in missing]
    absent = [str(out) for out in outs if not out.exists()]
    if absent:
        log(f"{what}: fars-eval exited 0 but wrote no {', '.join(absent)}")
        return 1
    timings.record(scenario, stage, seconds)
    wall = _read_json(outs[0]).get("wall_s")
    if isinstance(wall, int | float):
        timings.record(scenario, f"{stage}_loop", wall)
    log(f"{what}: done in {seconds:.1f} s")
    return 0


def trajectory_cache(run_dir: Path, scenario: str | None = None) -> Path:
    """Where a folder's trajectories figure keeps its flights: ``trajectories.npz``,
    or ``trajectories_<scenario>.npz`` for a scenario of a one-program study."""
    return run_dir / ("trajectories.npz" if scenario is None
                      else f"trajectories_{scenario}.npz")  # fmt: skip


def _trajectory_data(
    run_dir: Path,
    eval_json: Mapping[str, Any],
    flier: Callable[[], TrajectoriesFn | str],
    scenario: str | None = None,
) -> dict[str, Any] | str:
    """The cached or freshly flown trajectories of the best run, or why none
    (``flier``: the trajectories function or why there is none, asked only when the
    run must fly; ``scenario``: that scenario's runs of a one-program study's folder,
    cached as ``trajectories_<scenario>.npz``)."""
    import numpy as np

    cache = trajectory_cache(run_dir, scenario)
    if cache.exists():
        with np.load(cache) as data:
            return {k: data[k] for k in data.files}
    if not _has_checkpoint(run_dir):
        return f"no checkpoint in {run_dir}"
    trajectories = flier()
    if isinstance(trajectories, str):
        return trajectories
    config_path = run_dir / "config.json"
    config = _read_json(config_path) if config_path.exists() else None
    index = best_run_index(eval_json, config)
    best = max(eval_json["runs"], key=lambda r: r["final_gate_success"])
    traj = dict(
        trajectories(str(run_dir), run_index=index, num_tracks=NUM_TRACKS, seed=0)
    )
    traj.update(run_index=index, run_seed=best["seed"], run_reward=best["reward"])
    tmp = cache.with_name(f"{cache.stem}.tmp.npz")
    # compressed: half the size (the GPU jobs' copies of docs/data count against the
    # lent machine's 64 MiB); np.load reads either
    np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in traj.items()})
    os.replace(tmp, cache)
    return traj


def stage_figures(p: Protocol, timings: Timings, flier: Flier) -> int:
    """Draws every figure, the table and runs.md; returns 1 if a figure failed
    (``flier``: the trajectories function, asked for at the first flight)."""
    from experiments import figures as fg
    from fars_jax.ppo.evaluate import eval_file_name

    metrics_by: dict[str, list[dict[str, Any]]] = {}
    # every policy's evaluations (the mode's first), by policy then scenario
    evals: dict[str, dict[str, dict[str, Any]]] = {
        policy: {} for policy in dict.fromkeys(("mode", *p.policies))
    }
    study = p.run_dir(STUDY)
    if p.one_program and (study / "config.json").exists():
        metrics_by = fg.read_study_metrics(study)
        for policy, by in evals.items():
            by.update(fg.read_study_eval(study, eval_file_name(policy)))
    for scenario in [] if p.one_program else SCENARIOS:
        run_dir = p.run_dir(scenario)
        if (run_dir / "metrics.jsonl").exists():
            metrics_by[scenario] = fg.read_metrics(run_dir / "metrics.jsonl")
        for policy, by in evals.items():
            if (run_dir / eval_file_name(policy)).exists():
                by[scenario] = fg.read_eval(run_dir / eval_file_name(policy))
    eval_by = evals.pop("mode")  # the protocol's; the others are table columns
    policy_evals = evals
    if not metrics_by and not eval_by:
        log(
            f"figures: no metrics.jsonl or eval.json under {p.results}, nothing to draw"
        )
        return 1
    failed = 0

    def save(fig: Any, name: str) -> None:
        log(f"figures: {fg.save_figure(fig, p.figures_dir / name, dpi=DPI)}")

    for scenario in fg.ordered([*metrics_by, *eval_by], SCENARIOS):
        start = time.perf_counter()
        if scenario in metrics_by:
            fig = fg.training_curves({scenario: metrics_by[scenario]})
            save(fig, f"training_curves_{scenario}.png")
        if scenario in eval_by:
            fig = fg.per_gate_success({scenario: eval_by[scenario]})
            save(fig, f"per_gate_{scenario}.png")
            # a study's runs are in its one folder, cached per scenario
            folder, part = (
                (study, scenario) if p.one_program else (p.run_dir(scenario), None)
            )
            try:
                traj = _trajectory_data(folder, eval_by[scenario], flier, part)
            except Exception as err:  # one figure must not stop the rest
                traj = f"trajectories failed: {type(err).__name__}: {err}"
                failed = 1
            if isinstance(traj, str):
                log(f"figures: {scenario} trajectories skipped: {traj}")
            else:
                fig = fg.trajectory_plot(traj)
                if "run_seed" in traj:
                    fig.suptitle(
                        f"{scenario}: best run ({str(traj['run_reward'])}, "
                        f"seed {int(traj['run_seed'])})"
                    )
                save(fig, f"trajectories_{scenario}.png")
        timings.record(scenario, "figures", time.perf_counter() - start)
    if len(metrics_by) > 1:
        save(fg.training_curves(metrics_by), "training_curves_all.png")
    if len(eval_by) > 1:
        save(fg.per_gate_success(eval_by), "per_gate_all.png")
    table = write_table(p.results, eval_by, metrics_by, policy_evals)
    log(f"figures: table {p.results / 'table.md'}\n{table}")
    if eval_by:
        from experiments import run_outcomes as ro

        rows = ro.run_rows(eval_by, metrics_by)
        save(
            fg.speed_and_spread(rows, fg.iteration_budgets(metrics_by)),
            "speed_and_spread.png",
        )
        counts = write_run_outcomes(p.results, rows)
        log(f"figures: runs {p.results / 'runs.md'}: {counts}")
    return failed


# --------------------------------------------------------------------------- main


def main(
    argv: Sequence[str] | None = None,
    *,
    train: CliRunner | None = None,
    evaluate: CliRunner | None = None,
    trajectories: TrajectoriesFn | str | None = None,
) -> int:
    """Runs the protocol; returns the exit code.

    Args:
        argv: command-line arguments (default ``sys.argv[1:]``).
        train: runs ``fars-train`` with an argv list (default: a child process).
        evaluate: runs ``fars-eval`` with an argv list (default: a child process).
        trajectories: ``fars_jax.ppo.evaluate.trajectories`` or a stand-in (default:
            imported when first needed).
    """
    p = parse_args(argv)
    children = dict(os.environ)  # the children's environment, as it was given
    train = train or _subprocess_runner("train_main", children)
    evaluate = evaluate or _subprocess_runner("eval_main", children)
    flier = Flier(trajectories)
    warmer = None
    if "figures" in p.stages and "eval" in p.stages:
        warmer = FlightWarmer(flier)
    p.results.mkdir(parents=True, exist_ok=True)
    timings = Timings(p.results / "timings.json")
    log(
        f"results {p.results}: scenarios {','.join(p.scenarios)}, rewards "
        f"{','.join(p.rewards)}, seeds {','.join(map(str, p.seeds))}, stages "
        f"{','.join(p.stages)}"
    )
    try:
        for scenario in p.units:
            if "train" in p.stages:
                rc = stage_train(p, scenario, train, timings)
                if rc:
                    return rc
            if "eval" in p.stages:
                if warmer is not None:
                    parts = p.scenarios if p.one_program else [None]
                    warmer.start(p.run_dir(scenario), parts)
                rc = stage_eval(p, scenario, evaluate, timings)
                if rc:
                    return rc
        if "figures" in p.stages:
            if warmer is not None:
                warmer.join()
            return stage_figures(p, timings, flier)
    except KeyboardInterrupt:
        log("interrupted; run the same command again to continue")
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
