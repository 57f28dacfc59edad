"""Console scripts ``fars-train`` and ``fars-eval``.

Exit codes: 0 success, 1 the run failed (non-finite values), 2 bad input (unknown
choice, existing --out without --resume, missing/mismatched checkpoint), 130
interrupted (a checkpoint was saved; ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from fars_jax.options import CAMERAS

EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130
DEFAULT_SCENARIO, DEFAULT_REWARD, DEFAULT_SEED = "easy", "mamdani", 0
"""fars-train's run when --scenario, --reward(s), --seed(s) are not given."""


class _DefaultsHelp(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults in the help, but not "(default: None)": a None default
    means "not given" here, and the help text says what then happens."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None:
            return action.help
        return super()._get_help_string(action)


def _fail(message: str, code: int = EXIT_USAGE) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(code)


def _add_compile_cache(p: argparse.ArgumentParser) -> None:
    """``--compile-cache DIR|off`` (fars_jax.compile_cache)."""
    p.add_argument(
        "--compile-cache",
        default=None,
        metavar="DIR|off",
        help="JAX's persistent compilation cache: a program compiled once loads in "
        "seconds in later runs (default: $FARS_JAX_COMPILE_CACHE, a cache JAX "
        "already has, else ~/.cache/fars_jax/xla)",
    )


def _use_compile_cache(p: argparse.ArgumentParser, flag: str | None) -> None:
    """Enable the cache before anything compiles; a folder that cannot be used is
    a usage error (exit 2)."""
    from fars_jax.compile_cache import CompileCacheError, enable_compile_cache

    try:
        enable_compile_cache(flag)
    except CompileCacheError as err:
        p.error(str(err))


def _train_parser() -> argparse.ArgumentParser:
    from fars_jax.env import REWARDS, SCENARIOS
    from fars_jax.env.racing import ENV_CHOICES, ENV_PRESETS
    from fars_jax.options import describe_choices
    from fars_jax.ppo.config import PPO_CHOICES, PRESETS
    from fars_jax.ppo.distributed import ENV_HELP
    from fars_jax.ppo.run import sweepable_fields
    from fars_jax.ppo.shard_envs import SHARD_MODES

    p = argparse.ArgumentParser(
        prog="fars-train",
        description=(
            "Train PPO drone racers. All (reward, seed) pairs of --rewards x --seeds "
            "train as ONE vmapped program. Writes DIR/config.json, DIR/metrics.jsonl, "
            "DIR/tb/ (TensorBoard), DIR/checkpoints/ and DIR/timings.json."
        ),
        formatter_class=_DefaultsHelp,
    )
    # None, not the default value: a given option is one on the command line
    # (--resume and --from tell "--reward mamdani" from nothing said)
    p.add_argument(
        "--scenario",
        choices=list(SCENARIOS),
        default=None,
        help=f"track family (default: {DEFAULT_SCENARIO})",
    )
    p.add_argument(
        "--reward",
        choices=list(REWARDS),
        default=None,
        help=f"reward formulation (one run; default: {DEFAULT_REWARD})",
    )
    p.add_argument(
        "--rewards",
        default=None,
        help=f"comma list of formulations, from {','.join(REWARDS)}; "
        "overrides --reward",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help=f"seed (one run; default: {DEFAULT_SEED})",
    )
    p.add_argument(
        "--seeds",
        default=None,
        help="comma list of integer seeds, e.g. 5,8,16,32,36; overrides --seed",
    )
    p.add_argument("--out", required=True, type=Path, help="run folder DIR")
    p.add_argument(
        "--preset",
        choices=list(PRESETS),
        default=None,
        help="hyperparameter preset (default: paper on a GPU, cpu otherwise)",
    )
    for flag, what in (
        ("--num-envs", "environments per run"),
        ("--horizon", "steps per rollout"),
        ("--iterations", "PPO iterations"),
    ):
        p.add_argument(
            flag, type=int, default=None, help=f"{what} (default: the preset's)"
        )
    p.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="iterations per compiled chunk (log/checkpoint granularity)",
    )
    p.add_argument("--checkpoint-every", type=int, default=None)
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override any PPOConfig field of the preset, repeatable, e.g. --set "
        "normalize_observations=false --set kl_target=none (docs/ppo.md lists them); "
        "choices: " + describe_choices(PPO_CHOICES),
    )
    p.add_argument(
        "--env",
        dest="env_overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override an EnvConfig field or reward weight, repeatable, e.g. --env "
        "vd_speed=closing --env die=5 (docs/env.md, docs/rewards.md); choices: "
        + describe_choices(ENV_CHOICES),
    )
    p.add_argument(
        "--env-preset",
        choices=list(ENV_PRESETS),
        default=None,
        help="a named set of --env overrides applied first (paper-literal: the "
        "paper's text where it is clear; docs/rewards.md)",
    )
    p.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="FIELD=V1,V2[,...]",
        help="train every value of a traced field as its own variant, repeatable (the "
        "cross product with --rewards x --seeds, ONE compiled program); fields: "
        + ", ".join(sweepable_fields()),
    )
    p.add_argument(
        "--skip-variant",
        action="append",
        default=[],
        metavar="FIELD=V[,FIELD=V...]",
        help="leave out the variants of the --sweep cross product that have all of "
        "these values, repeatable (one-at-a-time changes beside a control in one "
        "program: --sweep a=0,1 --sweep b=0,1 --skip-variant a=1,b=1)",
    )
    p.add_argument(
        "--fuzzy-spec",
        type=Path,
        default=None,
        metavar="FILE.json",
        help="train r_vd with this fuzzy system (the JSON that fars-fuzzy writes: a "
        "Mamdani or Sugeno system; replaces the default one of its kind)",
    )
    p.add_argument(
        "--from",
        dest="branch_from",
        default=None,
        metavar="DIR[:ITERATION]",
        help="branch a run: continue DIR's runs (parameters, optimiser, normaliser; "
        "its latest or the given kept checkpoint) into --out under the --set/--env/"
        "--sweep given here (the rest as in DIR; --rewards/--seeds, and --sweep of a "
        "field DIR swept, e.g. scenario=hard: only those of its runs); --iterations "
        "must exceed DIR's",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its latest checkpoint "
        "(--iterations may extend it)",
    )
    p.add_argument(
        "--devices",
        default=None,
        metavar="all|N",
        help="spread the runs over N local devices (all: every one); the run count is "
        "padded to a multiple of N with copies that are never written (default: 1)",
    )
    p.add_argument(
        "--shard",
        choices=SHARD_MODES,
        default=SHARD_MODES[0],
        help="what --devices splits: the runs (each device trains its own, no "
        "communication) or every run's envs (one large run over N devices, gradients "
        "and statistics averaged across them each SGD step; a new folder gets "
        "env_shards=N, so num_envs must divide by N x num_minibatches; docs/ppo.md)",
    )
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="plain lines instead of a progress bar (the default when stderr is "
        "not a terminal)",
    )
    _add_compile_cache(p)
    p.add_argument(
        "--distributed",
        action="store_true",
        help="one job over several processes/hosts (jax.distributed): each trains "
        "its share of the runs on its --devices, process 0 alone writes --out (the "
        "others need no access to it); start the same command on every process with "
        + ENV_HELP
        + " (docs/distributed.md)",
    )
    return p


def _start_distributed(prog: str) -> bool:
    """``jax.distributed.initialize`` for --distributed (exit 2 with the reason when
    the settings are bad or the coordinator cannot be reached). True on process 0."""
    import jax

    from fars_jax.ppo.distributed import DistributedError, initialize

    try:
        s = initialize()
    except DistributedError as err:
        _fail(str(err))
    print(
        f"{prog}: process {s.process_id} of {s.num_processes}, "
        f"{jax.local_device_count()} local device(s), coordinator {s.coordinator}",
        file=sys.stderr,
    )
    return s.process_id == 0


@contextlib.contextmanager
def _leading():
    """Process 0 of --distributed: an end before training (an error: its exit
    status; a finished folder: 0) ends the other processes with the same status."""
    from fars_jax.ppo.distributed import publish

    try:
        yield
    except SystemExit as err:
        publish("cli", {"exit": err.code if isinstance(err.code, int) else 1})
        raise
    except BaseException:
        publish("cli", {"exit": EXIT_FAILED})
        raise
    publish("cli", {"exit": 0})


def _follow(args: argparse.Namespace) -> None:
    """A process other than 0 of --distributed: train what process 0 decided (its
    spec and folder), or end as it did."""
    from fars_jax.ppo.distributed import receive
    from fars_jax.ppo.run import SweepSpec

    message = receive("cli")
    if "exit" in message:
        if message["exit"]:
            print(
                f"fars-train: process 0 stopped (exit status {message['exit']})",
                file=sys.stderr,
            )
        raise SystemExit(message["exit"])
    spec = SweepSpec.from_dict(message["spec"])
    _train_and_report(spec, Path(message["out"]), message["resume"], args)


def _spec_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser):
    import jax

    from fars_jax.env.racing import env_preset_items, parse_env_overrides
    from fars_jax.ppo.config import parse_overrides, preset
    from fars_jax.ppo.run import (
        SweepSpec,
        check_sweep,
        parse_skip_variants,
        parse_sweep,
    )

    try:
        rewards, seeds = _picked_runs(args)
        rewards, seeds = rewards or (DEFAULT_REWARD,), seeds or (DEFAULT_SEED,)
        name = args.preset or ("cpu" if jax.default_backend() == "cpu" else "paper")
        overrides = {
            k: v
            for k, v in {
                "num_envs": args.num_envs,
                "horizon": args.horizon,
                "iterations": args.iterations,
                "chunk_iterations": args.chunk,
                "checkpoint_every": args.checkpoint_every,
            }.items()
            if v is not None
        }
        overrides.update(parse_overrides(args.overrides))
        config = preset(name, **overrides)
        env_overrides = parse_env_overrides(
            env_preset_items(args.env_preset) + list(args.env_overrides)
        )
        sweep = parse_sweep(args.sweep)
        spec = SweepSpec(
            args.scenario or DEFAULT_SCENARIO,
            rewards,
            seeds,
            config,
            env_overrides,
            sweep=sweep,
            fuzzy_spec=_read_fuzzy_spec(args.fuzzy_spec),
            skip_variants=parse_skip_variants(args.skip_variant, sweep),
        )
        check_sweep(spec)
    except ValueError as err:
        parser.error(str(err))
    return spec


def _read_fuzzy_spec(path: Path | None) -> dict | None:
    """The system of --fuzzy-spec (ValueError naming the problem)."""
    if path is None:
        return None
    from fars_jax.fuzzy.cli import read_spec

    try:
        return read_spec(str(path))
    except ValueError as err:
        raise ValueError(f"--fuzzy-spec: {err}") from err


def _picked_runs(
    args: argparse.Namespace,
) -> tuple[tuple[str, ...] | None, tuple[int, ...] | None]:
    """The rewards and seeds that ``--reward(s)`` / ``--seed(s)`` name (the plural
    wins), None where neither is given (ValueError: an unknown reward, a bad list)."""
    from fars_jax.env import REWARDS
    from fars_jax.ppo.run import parse_list

    rewards = (
        parse_list(args.rewards, str, "rewards", REWARDS)
        if args.rewards
        else None
        if args.reward is None
        else (args.reward,)
    )
    seeds = (
        parse_list(args.seeds, int, "seeds")
        if args.seeds
        else None
        if args.seed is None
        else (args.seed,)
    )
    return rewards, seeds


def _branch_runs(
    args: argparse.Namespace, saved
) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """The rewards and seeds a branch continues: the source's, or the subset that
    ``--reward(s)`` / ``--seed(s)`` name (ValueError: one the source has not)."""
    rewards, seeds = _picked_runs(args)
    rewards, seeds = rewards or saved.rewards, seeds or saved.seeds
    for name, picked, have in (
        ("rewards", rewards, saved.rewards),
        ("seeds", seeds, saved.seeds),
    ):
        missing = [x for x in picked if x not in have]
        if missing:
            raise ValueError(
                f"--from: {name} {', '.join(map(str, missing))} not in the source "
                f"folder (its {name}: {', '.join(map(str, have))}); a branch "
                "continues some or all of its runs"
            )
    return rewards, seeds


def _check_narrowed(sweep: dict[str, tuple], saved: dict[str, Sequence]) -> None:
    """A branch's ``--sweep`` of a field the source swept must pick some of its
    values (``--sweep scenario=hard`` continues a one-program study's Hard runs):
    a new value has no source run to continue.

    Raises:
        ValueError: a value the source did not train, naming the source's values.
    """
    for name in sorted(set(sweep) & set(saved)):
        new = [v for v in sweep[name] if v not in list(saved[name])]
        if new:
            have = ", ".join(map(str, saved[name]))
            raise ValueError(
                f"--sweep {name}={','.join(map(str, new))}: not swept in the source "
                f"folder (its {name}: {have}); a branch can add sweep fields or pick "
                f"some values of the source's"
            )


def _branch_spec(args: argparse.Namespace, parser, saved):
    """The branch's SweepSpec: ``saved`` with this command's options on top."""
    from fars_jax.env.racing import env_preset_items, parse_env_overrides
    from fars_jax.ppo.config import parse_overrides
    from fars_jax.ppo.run import check_sweep, parse_skip_variants, parse_sweep

    try:
        rewards, seeds = _branch_runs(args, saved)
        sizes = {
            "horizon": args.horizon,
            "iterations": args.iterations,
            "chunk_iterations": args.chunk,
            "checkpoint_every": args.checkpoint_every,
            "num_envs": args.num_envs,
        }
        train = dataclasses.replace(
            saved.train,
            **{k: v for k, v in sizes.items() if v is not None},
            **parse_overrides(args.overrides),
        )
        env = parse_env_overrides(
            env_preset_items(args.env_preset) + list(args.env_overrides)
        )
        sweep = parse_sweep(args.sweep)
        _check_narrowed(sweep, saved.sweep)
        sweep = {**saved.sweep, **sweep}
        spec = dataclasses.replace(
            saved,
            rewards=rewards,
            seeds=seeds,
            train=train,
            env_overrides={**saved.env_overrides, **env},
            sweep=sweep,
            fuzzy_spec=_read_fuzzy_spec(args.fuzzy_spec) or saved.fuzzy_spec,
            # the source's left-out variants have no runs to continue
            skip_variants=saved.skip_variants
            + parse_skip_variants(args.skip_variant, sweep),
        )
        check_sweep(spec)
    except ValueError as err:
        parser.error(str(err))
    return spec


def _saved_spec(folder: Path, prefix: str):
    """The SweepSpec of a fars-train folder, or exit 2 with ``prefix`` + why not."""
    from fars_jax.ppo.checkpoint import CheckpointError, read_json
    from fars_jax.ppo.run import CONFIG_FILE, SweepSpec

    try:
        return SweepSpec.from_dict(read_json(folder / CONFIG_FILE))
    except CheckpointError as err:
        _fail(f"{prefix}{err}")


def _given(args: argparse.Namespace, parser: argparse.ArgumentParser) -> set[str]:
    """The options given on the command line (those not at their default)."""
    return {
        a.dest
        for a in parser._actions
        if a.dest in vars(args) and getattr(args, a.dest) != a.default
    }


def _branch(args: argparse.Namespace, parser) -> None:
    """``fars-train --from DIR[:ITERATION] --out NEW ...``."""
    from fars_jax.ppo.checkpoint import CheckpointError
    from fars_jax.ppo.run import branch_folder

    text = args.branch_from
    source, sep, it_text = text.rpartition(":")
    if not sep or not it_text.isdigit():
        source, it_text = text, ""
    source_dir, iteration = Path(source), int(it_text) if it_text else None
    if args.resume:
        _fail("--from starts a new folder; continue it later with --resume alone")
    out: Path = args.out
    if out.exists() and any(out.iterdir()):
        _fail(f"--out {out} exists and is not empty; choose another folder")
    saved = _saved_spec(source_dir, "--from: ")
    given = _given(args, parser)
    if {"scenario", "preset"} & given:
        _fail(
            "--from keeps the source folder's scenario and preset; change settings "
            "with --set/--env/--sweep (--rewards/--seeds pick some of its runs)"
        )
    spec = _branch_spec(args, parser, saved)
    spec = _placed(args, spec, fresh=True)
    try:
        start = branch_folder(source_dir, iteration, spec, out)
    except CheckpointError as err:
        _fail(f"--from: {err}")
    except ValueError as err:
        _fail(str(err))
    print(
        f"fars-train: branched {len(spec.runs)} run(s) of {source_dir} at iteration "
        f"{start} -> {out}",
        file=sys.stderr,
    )
    _train_and_report(spec, out, True, args)


def train_main(argv: Sequence[str] | None = None) -> None:
    """Entry point of ``fars-train``."""
    parser = _train_parser()
    args = parser.parse_args(argv)
    _use_compile_cache(parser, args.compile_cache)
    if not args.distributed:
        _train(args, parser)
        return
    from fars_jax.ppo.distributed import fail_fast

    with fail_fast():
        if not _start_distributed("fars-train"):
            _follow(args)
        else:
            with _leading():
                _train(args, parser)


def _train(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    """fars-train after parsing (on process 0 only, under --distributed)."""
    from fars_jax.ppo.run import CONFIG_FILE

    out: Path = args.out
    if args.branch_from is not None:
        _branch(args, parser)
        return
    if args.resume:
        # Unspecified options come from the folder, so `--resume` alone suffices.
        saved = _saved_spec(out, "cannot resume: ")
        given = _given(args, parser)
        kept = {"overrides", "env_overrides", "env_preset", "sweep", "skip_variant",
                "fuzzy_spec"}  # fmt: skip
        if kept & given:
            _fail(
                "--set/--env/--sweep/--skip-variant/--fuzzy-spec cannot be combined "
                f"with --resume: a resumed run keeps the settings in "
                f"{out / CONFIG_FILE} (only --iterations may extend it)"
            )
        if "scenario" not in given:
            args.scenario = saved.scenario
        if not {"reward", "rewards"} & given:
            args.rewards = ",".join(saved.rewards)
        if not {"seed", "seeds"} & given:
            args.seeds = ",".join(map(str, saved.seeds))
        spec = _spec_from_args(args, parser)
        fields = {
            "num_envs": "num_envs",
            "horizon": "horizon",
            "iterations": "iterations",
            "chunk": "chunk_iterations",
            "checkpoint_every": "checkpoint_every",
        }
        train = dataclasses.replace(
            saved.train,
            **{f: getattr(spec.train, f) for d, f in fields.items() if d in given},
        )
        spec = dataclasses.replace(
            spec,
            train=train,
            env_overrides=dict(saved.env_overrides),
            sweep=dict(saved.sweep),
            skip_variants=saved.skip_variants,
            fuzzy_spec=saved.fuzzy_spec,
        )
        from fars_jax.ppo.checkpoint import Checkpoints

        done = Checkpoints(out / "checkpoints").latest()
        if done is not None and done >= spec.train.iterations:
            print(
                f"fars-train: {out} is finished (iteration {done} of "
                f"{spec.train.iterations}); nothing to do. Pass --iterations N > "
                f"{done} with --resume to extend it",
                file=sys.stderr,
            )
            return
    else:
        if out.exists() and any(out.iterdir()):
            _fail(
                f"--out {out} exists and is not empty; pass --resume to continue "
                "it or choose another folder"
            )
        spec = _spec_from_args(args, parser)

    spec = _placed(args, spec, fresh=not args.resume)
    runs = ", ".join(
        f"{r['reward']}/{r.get('variant_label', '') + '/' if 'variant' in r else ''}"
        f"seed{r['seed']}"
        for r in spec.runs
    )
    cfg = spec.train
    print(
        f"fars-train: {spec.scenario}, {len(spec.runs)} run(s) [{runs}], "
        f"{cfg.num_envs} envs x {cfg.horizon} steps x {cfg.iterations} iterations "
        f"-> {out}",
        file=sys.stderr,
    )
    _train_and_report(spec, out, args.resume, args)


def _placed(args: argparse.Namespace, spec, fresh: bool):
    """``spec`` ready for ``--shard envs`` on ``--devices`` (a new folder's env_shards
    set to the device count where it is 1), or exit 2 naming the sizes that would
    work; unchanged for ``--shard runs``. Runs before any folder is written."""
    if args.shard != "envs":
        return spec
    from fars_jax.ppo.devices import resolve_devices
    from fars_jax.ppo.shard_envs import check_env_shards, env_shards_for

    try:
        devices = resolve_devices(args.devices)
        if fresh:
            return dataclasses.replace(spec, train=env_shards_for(spec.train, devices))
        check_env_shards(spec.train, devices)
    except ValueError as err:
        _fail(str(err))
    return spec


def _train_and_report(spec, out: Path, resume: bool, args: argparse.Namespace) -> None:
    """train_folder with the CLI's messages and exit codes. A new folder that ends
    without a complete checkpoint (Ctrl-C or an error during set-up) is removed, so
    the same --out can simply be used again."""
    from fars_jax.ppo.checkpoint import CheckpointError, Checkpoints
    from fars_jax.ppo.distributed import is_leader, publish
    from fars_jax.ppo.run import RunFailedError, train_folder

    def resumable() -> bool:
        return (out / "config.json").exists() and Checkpoints(
            out / "checkpoints"
        ).latest() is not None

    def discard_if_half_made() -> None:
        if is_leader() and not resume and out.exists() and not resumable():
            shutil.rmtree(out, ignore_errors=True)
            print(f"removed the half-made folder {out}", file=sys.stderr)

    from fars_jax.ppo.devices import resolve_devices

    try:
        devices = resolve_devices(args.devices)
    except ValueError as err:
        _fail(str(err))
    if args.distributed and is_leader():  # the other processes join in
        publish("cli", {"spec": spec.to_dict(), "out": str(out), "resume": resume})
    try:
        timings = train_folder(
            spec,
            out,
            resume=resume,
            progress=not args.no_progress and sys.stderr.isatty(),
            devices=devices,
            shard=args.shard,
        )
    except CheckpointError as err:
        _fail(str(err))
    except RunFailedError as err:
        _fail(str(err), EXIT_FAILED)
    except KeyboardInterrupt:
        if not is_leader():
            raise SystemExit(EXIT_INTERRUPTED) from None
        if resumable():
            hint = f"; resume with: fars-train --out {out} --resume"
        else:
            discard_if_half_made()
            hint = " before the first checkpoint; nothing to resume"
        print(f"interrupted{hint}", file=sys.stderr)
        raise SystemExit(EXIT_INTERRUPTED) from None
    except Exception:
        discard_if_half_made()
        raise
    print(
        f"done: {timings['iterations']} iterations in {timings['train_s']:.1f}s "
        f"(+{timings['compile_s']:.1f}s compile), "
        f"{timings['env_steps_per_s']:,.0f} env-steps/s on {timings['device']}",
        file=sys.stderr,
    )
    if is_leader():
        print(_summary(out), file=sys.stderr)


def _summary(out: Path) -> str:
    """What the last iteration reached (per run, training episodes) and the next
    commands, for the end of fars-train."""
    from fars_jax.ppo.run import METRICS_FILE

    rows = [json.loads(x) for x in (out / METRICS_FILE).read_text().splitlines() if x]
    last = max(r["iteration"] for r in rows)
    lines = [f"iteration {last} (training episodes, stochastic policy):"]
    for r in (r for r in rows if r["iteration"] == last):
        gates, success = r.get("gates_passed"), r.get("success_rate")
        what = (
            "no episode ended"
            if gates is None
            else (f"{gates:.2f} gates per episode, {success:.0%} laps")
        )
        name = r["reward"] + (f" v{r['variant']}" if "variant" in r else "")
        lines.append(f"  {name} seed {r['seed']}: {what}")
    lines += [
        f"files: {out}/ (config.json, metrics.jsonl, checkpoints/, tb/)",
        "next:",
        f"  fars-eval {out}                       # deterministic per-gate success",
        f"  python -m experiments.compare {out} --out {out}/figures   # curves",
        f"  tensorboard --logdir {out}/tb          # (pip install tensorboard)",
    ]
    return "\n".join(lines)


def eval_main(argv: Sequence[str] | None = None) -> None:
    """Entry point of ``fars-eval``."""
    p = argparse.ArgumentParser(
        prog="fars-eval",
        description=(
            "Evaluate every run of a fars-train folder on fresh random tracks of its "
            "scenario (the deterministic policy, or --policy); writes DIR/eval.json "
            "and prints a table."
        ),
        formatter_class=_DefaultsHelp,
    )
    p.add_argument("dir", type=Path, help="a fars-train output folder")
    _add_compile_cache(p)
    p.add_argument("--episodes", type=int, default=5000, help="episodes per run")
    p.add_argument("--seed", type=int, default=1_000_003, help="seed of the tracks")
    p.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="episodes per compiled call (default: all on GPU, 512 on CPU)",
    )
    p.add_argument(
        "--iteration",
        type=int,
        default=None,
        help="evaluate the checkpoint saved at this iteration (default: the latest; "
        "fars-train keeps the last two)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="default: DIR/eval.json; with --video the video, FILE.mp4 or FILE.gif "
        "(default DIR/eval_video.mp4)",
    )
    p.add_argument(
        "--video",
        type=int,
        default=None,
        metavar="N",
        help="instead of scoring, render the first N episodes of this evaluation "
        "(same --episodes/--seed: same tracks) of each run (fars_jax.render)",
    )
    p.add_argument(
        "--video-from",
        type=int,
        default=0,
        metavar="E",
        help="with --video: render episodes E..E+N-1 instead of the first N (a lap "
        "named in an earlier video's FILE.json, say)",
    )
    p.add_argument("--camera", choices=CAMERAS, default="chase")
    p.add_argument("--run", type=int, default=None, help="with --video: only run I")
    from fars_jax.env.scenarios import SCENARIOS

    p.add_argument(
        "--scenario",
        choices=list(SCENARIOS),
        default=None,
        help="score every run on this scenario's tracks instead of its own (how a "
        "policy transfers); default --out DIR/eval_<scenario>.json",
    )
    from fars_jax.ppo.evaluate import EVAL_POLICIES

    p.add_argument(
        "--policy",
        default=EVAL_POLICIES[0],
        metavar="|".join(EVAL_POLICIES),
        help="the action scored: the distribution's mode (deterministic, the "
        "protocol's), its mean (the stochastic policy's expected action) or a "
        "sample (the actions training draws, a noise stream per episode); a comma "
        "list scores each on the same tracks with one compiled program. Other "
        "than mode, default --out DIR/eval_<policy>.json (with --scenario S: "
        "eval_S_<policy>.json)",
    )
    from fars_jax.ppo.run import POLICY_WEIGHTS

    p.add_argument(
        "--weights",
        choices=POLICY_WEIGHTS,
        default=None,
        help="fly the policies' last weights, or their moving average over the "
        "last iterations (runs trained with policy_average); default: the "
        "average where the runs kept one, else the last. Named, default --out "
        "DIR/eval_<weights>.json (after any _<policy>)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing --out (eval.json); without it fars-eval refuses",
    )
    p.add_argument(
        "--devices",
        default=None,
        metavar="all|N",
        help="spread the runs over N local devices (all: every one; default 1)",
    )
    from fars_jax.ppo.distributed import ENV_HELP

    p.add_argument(
        "--distributed",
        action="store_true",
        help="one evaluation over several processes/hosts (jax.distributed, as "
        "fars-train --distributed): process 0 reads DIR and writes the result, each "
        "process scores its share of the runs on its --devices; start the same "
        "command on every process with " + ENV_HELP,
    )
    args = p.parse_args(argv)
    _use_compile_cache(p, args.compile_cache)
    from fars_jax.ppo.run import parse_list

    try:
        args.policies = parse_list(args.policy, str, "policy", EVAL_POLICIES)
    except ValueError as err:
        p.error(str(err))
    if args.out is not None and len(args.policies) > 1 and args.video is None:
        p.error(
            "--out names one file; with several --policy values each goes to "
            "DIR/eval_<policy>.json (drop --out)"
        )
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.batch_size is not None and args.batch_size < 1:
        p.error(f"--batch-size must be >= 1, got {args.batch_size}")
    if args.scenario is not None and args.video is not None:
        p.error("--scenario scores on other tracks; a --video flies the run's own")
    if args.video is not None:
        if args.policies != EVAL_POLICIES[:1]:
            p.error(f"--video renders the policy's mode; drop --policy {args.policy}")
        if args.distributed:
            p.error("--video renders on one process; run it without --distributed")
        from fars_jax.render import eval_video

        try:
            out, rows = eval_video(
                args.dir, args.video, args.out, args.camera, args.run,
                args.episodes, args.seed, args.iteration, start=args.video_from,
                weights=args.weights,
            )  # fmt: skip
        except ValueError as err:  # ExportError, RenderError: bad input, no OpenGL
            _fail(str(err))
        print(f"wrote {out} ({len(rows)} episodes)", file=sys.stderr)
        return
    if args.run is not None or args.video_from:
        p.error(
            "--run and --video-from select what a --video shows; fars-eval scores "
            "every episode of every run"
        )
    if not args.distributed:
        _score(args)
        return
    from fars_jax.ppo.distributed import fail_fast

    with fail_fast():
        _start_distributed("fars-eval")  # before anything asks JAX for a device
        _score(args)


def _eval_out(args: argparse.Namespace, policy: str) -> Path:
    """Where fars-eval writes ``policy``'s scores: --out, else DIR/eval.json (with
    --scenario S: DIR/eval_S.json; a policy other than mode adds _<policy>, named
    --weights _<weights>)."""
    from fars_jax.ppo.evaluate import eval_file_name

    name = eval_file_name(policy, args.scenario, args.weights)  # named: a suffix
    return args.out or args.dir / name


def _on_scenario(scenario: str, spec, states):
    """(trainer, states) flying ``scenario``'s tracks: the env built for it (its
    gates, so MJX's contacts are right too) and each run's EnvParams with its
    `TrackParams`; weights, fuzzy systems and policies stay the runs' own."""
    import jax
    import jax.numpy as jnp

    from fars_jax.env import track_params
    from fars_jax.ppo.run import racing_trainer

    trainer = racing_trainer(spec, scenario)
    runs = states.reward_index.shape[0]
    track = jax.tree.map(
        lambda x: jnp.broadcast_to(x, (runs, *x.shape)), track_params(scenario)
    )
    return trainer, states.replace(env_params=states.env_params.replace(track=track))


def _eval_inputs(args: argparse.Namespace):
    """(spec, trainer, states, iteration) of the folder to score. Under
    --distributed process 0 alone reads it and tells the others the spec (or the
    error every process then exits 2 with); theirs ``states`` is the run states'
    shape (``jax.eval_shape``), to be filled from process 0's."""
    import jax

    from fars_jax.ppo.checkpoint import CheckpointError
    from fars_jax.ppo.distributed import is_leader, publish, receive
    from fars_jax.ppo.run import SweepSpec, build, load_run

    if not is_leader():
        message = receive("eval")
        if "error" in message:
            _fail(f"process 0 stopped: {message['error']}")
        spec = SweepSpec.from_dict(message["spec"])
        trainer, inputs = build(spec)
        like = jax.eval_shape(trainer.init_runs, *inputs)
        return spec, trainer, like, message["iteration"]
    try:
        for out in (_eval_out(args, policy) for policy in args.policies):
            if out.exists() and not args.force:
                raise ValueError(
                    f"{out} exists (an earlier evaluation); pass --force to replace "
                    "it or --out another file"
                )
        loaded = load_run(args.dir, iteration=args.iteration, weights=args.weights)
    except (CheckpointError, ValueError) as err:
        publish("eval", {"error": str(err)})  # a no-op on one process
        _fail(str(err))
    publish("eval", {"spec": loaded.spec.to_dict(), "iteration": loaded.iteration})
    return loaded.spec, loaded.trainer, loaded.states, loaded.iteration


def _score(args: argparse.Namespace) -> None:
    """Evaluate every run of ``args.dir`` (this process's share under
    --distributed, gathered on process 0) and write eval.json on process 0."""
    from fars_jax.ppo.devices import resolve_devices

    try:
        devices = resolve_devices(args.devices)
    except ValueError as err:
        _fail(str(err))
    from fars_jax.env import SCENARIOS
    from fars_jax.ppo.distributed import Share
    from fars_jax.ppo.evaluate import (
        EpisodeOutcomes,
        evaluate_policies,
        format_table,
        summarize,
    )
    from fars_jax.ppo.run import resolve_weights, run_scenario

    spec, trainer, states, iteration = _eval_inputs(args)
    weights = resolve_weights(spec, args.weights)  # checked by process 0's load
    share = Share.here(len(spec.runs))
    if share.processes > 1:  # process 0's checkpoint, this process's runs of it
        leader_states = states if share.leader else None
        states = share.local(share.from_leader(leader_states, like=states))
    if args.scenario is not None:
        trainer, states = _on_scenario(args.scenario, spec, states)
    t0 = time.perf_counter()
    by_policy = evaluate_policies(
        trainer,
        states,
        args.episodes,
        args.policies,
        seed=args.seed,
        batch_size=args.batch_size,
        progress=share.leader,
        devices=devices,
    )
    fields = [f.name for f in dataclasses.fields(EpisodeOutcomes)]
    for policy, outcomes in by_policy.items():
        gathered = share.gather([getattr(outcomes, name) for name in fields])
        by_policy[policy] = EpisodeOutcomes(**dict(zip(fields, gathered, strict=True)))
    wall = time.perf_counter() - t0
    if not share.leader:
        return
    trained_on = [run_scenario(spec, r) for r in spec.runs]
    scenarios = [args.scenario or sc for sc in trained_on]
    for policy, outcomes in by_policy.items():
        result = {
            "scenario": spec.scenario if args.scenario is None else args.scenario,
            **({} if args.scenario is None else {"trained_on": trained_on}),
            "episodes": args.episodes,
            "iteration": iteration,
            "seed": args.seed,
            "policy": policy,
            "weights": weights,
            **summarize(
                outcomes,
                spec.runs,
                [SCENARIOS[sc].num_gates for sc in scenarios],
                float(trainer.env.dt),
                scenarios,
            ),
            # the evaluation's wall time, shared by the policies it scored together
            "wall_s": wall,
            **({} if len(by_policy) == 1 else {"scored_with": list(by_policy)}),
        }
        out = _eval_out(args, policy)
        out.write_text(json.dumps(result, indent=2) + "\n")
        print(format_table(result))
        print(
            f"wrote {out} ({args.episodes} episodes x {len(spec.runs)} runs, policy "
            f"{policy}, {weights} weights, in {wall:.1f}s, {share.processes} "
            "process(es))",
            file=sys.stderr,
        )


if __name__ == "__main__":
    train_main()
