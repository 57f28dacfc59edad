"""Performance benchmark: ``python -m fars_jax.bench [--quick] [--out FILE]``.

Measures, in one process on the current device, side by side:

1. bare ``mjx.step`` rollout of the racing model (vmap over envs, ``lax.scan``),
2. ``env.step`` of the training env (AutoReset + rewards + observations) with MJX's
   contacts (``contacts="mjx"``, the reference), as the trainer runs it (one reset
   state per env per rollout: ``AutoReset.step_from``) and through the Brax API
   (``AutoReset.step``, a reset computed on every step), and the trainer's path
   with ``contacts="analytic"`` (the default: MJX's contacts off),
3. the fuzzy r_vd reward for ``num_envs`` (distance, speed) pairs,
4. the PPO update alone (samples/s),
5. end-to-end training iterations for 1 run and for ``--runs`` vmapped runs (the env
   with ``--contacts``, as in 6),
6. (``--sections rate``, not in the default) end-to-end iterations of ``--runs`` runs
   at 100 Hz and at 50 Hz control (``decimation`` 1 and 2, the env otherwise as in 5):
   what the control rate costs an iteration and a second flown,

and prints each ratio to its floor: env.step against mjx.step, and end-to-end against
rollout (env.step x horizon) plus update. Each timing is the best of ``--repeats``
calls after a warm-up call, with ``block_until_ready``.

``--sections step,fuzzy,ppo,rate`` picks which of step (1 + 2), fuzzy (3), ppo (4 + 5)
and rate (6) to time (step, fuzzy and ppo by default); ``step`` alone answers "what does
the env add to MJX" in well under a minute on a GPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

SECTIONS: tuple[str, ...] = ("step", "fuzzy", "ppo", "rate")
"""What ``run`` can time: mjx.step vs env.step, the fuzzy reward, the PPO loop, the
PPO loop at two control rates."""

DEFAULT_SECTIONS: tuple[str, ...] = ("step", "fuzzy", "ppo")
"""What ``run`` times unless told: all but rate (two more compiled programs)."""

RATE_DECIMATIONS: tuple[int, ...] = (1, 2)
"""The rate section's `EnvConfig.decimation` values: 100 Hz and IsaacLab's 50 Hz."""


def check_sections(sections: tuple[str, ...]) -> None:
    """Raise ValueError naming the unknown names (or none given) and SECTIONS."""
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown or not sections:
        raise ValueError(
            f"unknown or no sections {unknown}; valid choices: {','.join(SECTIONS)}"
        )


def _best_time(fn: Callable[[], Any], repeats: int) -> float:
    jax.block_until_ready(fn())  # compile + warm up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def _timed_compile(fn, *args) -> tuple[Any, float]:
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def run(
    scenario: str = "easy",
    num_envs: int = 2048,
    horizon: int = 128,
    runs: int = 15,
    iterations: int = 5,
    repeats: int = 3,
    log: Callable[[str], None] = lambda line: None,
    sections: tuple[str, ...] = DEFAULT_SECTIONS,
    profile_dir: str | None = None,
    contacts: str | None = None,
    ppo_runs: tuple[int, ...] | None = None,
) -> dict[str, Any]:
    """Times ``sections`` (a subset of SECTIONS) and returns the results dict (one
    entry per timed part, ratios, and ``meta``); ``log`` gets a line per part. The
    ppo section times each run count of ``ppo_runs`` (default 1 and ``runs``). With
    ``profile_dir`` (and the ppo section), one chunk of the smallest of them is
    traced there with ``jax.profiler`` after it is timed (``python -m
    fars_jax.trace_summary DIR``).
    ``contacts`` is the ppo and rate sections' `EnvConfig.contacts` (None: the env's
    default; the step section times both)."""
    check_sections(sections)
    from fars_jax.env import AutoReset, make
    from fars_jax.env.racing import EnvConfig
    from fars_jax.ppo.config import preset
    from fars_jax.ppo.train import Trainer

    contacts = contacts or EnvConfig().contacts

    # the step section's reference: MJX's own contacts on the whole model (what
    # bare mjx.step runs), the analytic paths timed beside it
    env = make(scenario, "mamdani", contacts="mjx")
    train_env = AutoReset(env)
    steps = horizon
    results: dict[str, Any] = {"meta": _meta(scenario, num_envs, horizon, iterations)}
    results["meta"]["ppo_contacts"] = contacts
    if "step" in sections:
        _step_timings(results, env, train_env, num_envs, steps, repeats)
        log(
            f"mjx.step {results['mjx_step']['s_per_step'] * 1e3:.3f} ms, env.step "
            f"{results['env_step']['s_per_step'] * 1e3:.3f} ms, analytic contacts "
            f"{results['env_step_analytic']['s_per_step'] * 1e3:.3f} ms (the whole "
            f"model {results['env_step_analytic_full']['s_per_step'] * 1e3:.3f} ms), "
            "ratio "
            f"{results['ratio_env_to_mjx']:.2f} (reset every step: "
            f"{results['ratio_env_reset_every_step_to_mjx']:.2f})"
        )
    if "fuzzy" in sections:
        _fuzzy_timings(results, num_envs, steps, repeats, log)
    cfg = preset(
        "paper", num_envs=num_envs, horizon=horizon, chunk_iterations=iterations
    )
    if "ppo" in sections:
        # 4 + 5. PPO: update alone and whole iterations, 1 run and `runs` runs
        ppo_env = make(scenario, "mamdani", contacts=contacts)
        trainer = Trainer(cfg, ppo_env, train_wrapper=AutoReset)
        counts = sorted(set(ppo_runs or (1, runs)))
        for num_runs in counts:
            p = results[f"ppo_{num_runs}_runs"] = _ppo_timings(
                trainer, num_runs, iterations, repeats,
                profile_dir if num_runs == counts[0] else None,
            )  # fmt: skip
            log(
                f"PPO {num_runs} run(s): {p['iteration_s'] * 1e3:.1f} ms/iteration, "
                f"floor ratio {p['ratio_end_to_end_to_floor']:.2f}, "
                f"compile {p['chunk_compile_s']:.1f}s"
            )
    if "rate" in sections:
        results["rate"] = r = _rate_timings(
            cfg, scenario, contacts, runs, iterations, repeats
        )
        log(
            f"rate: {runs} run(s) at decimation 2 "
            f"x{r['ratio_iteration_2_to_1']:.2f} of decimation 1 an iteration, "
            f"x{r['ratio_second_flown_2_to_1']:.2f} a second flown"
        )
    return results


def _meta(scenario: str, num_envs: int, horizon: int, iterations: int) -> dict:
    return {
        "backend": jax.default_backend(),
        "device": jax.devices()[0].device_kind,
        "jax": jax.__version__,
        "mujoco_mjx": _version("mujoco-mjx"),
        "mujoco": _version("mujoco"),
        "brax": _version("brax"),
        "python": platform.python_version(),
        "scenario": scenario,
        "num_envs": num_envs,
        "horizon": horizon,
        "iterations_timed": iterations,
    }


def _step_timings(results, env, train_env, num_envs, steps, repeats):
    """1. bare mjx.step and 2. env.step rollouts of ``steps`` steps, into results."""
    from mujoco import mjx

    from fars_jax.env import AutoReset, batched_step, make

    keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
    state = jax.jit(jax.vmap(train_env.reset))(keys)
    model = env.mjx_model

    # 1. bare mjx.step
    @jax.jit
    def mjx_rollout(data):
        def body(d, _):
            return jax.vmap(mjx.step, in_axes=(None, 0))(model, d), None

        return jax.lax.scan(body, data, None, length=steps)[0]

    t = _best_time(lambda: mjx_rollout(state.pipeline_state), repeats)
    results["mjx_step"] = {
        "s_per_step": t / steps,
        "env_steps_per_s": num_envs * steps / t,
    }

    # 2. env.step (hover command plus noise so drones move and some episodes end), as
    # the trainer runs it (one reset state per env per rollout, AutoReset.step_from)
    # and through the Brax API (AutoReset.step: a reset computed every step).
    def env_rollout(per_rollout: bool, train_env=train_env):
        @jax.jit
        def rollout(s, key):
            k_spare, k_steps = jax.random.split(key)
            if per_rollout:
                env_step = batched_step(train_env, k_spare, num_envs)
            else:
                env_step = jax.vmap(train_env.step)

            def body(s, k):
                a = env.hover_action + 0.3 * jax.random.normal(k, (num_envs, 4))
                return env_step(s, jnp.clip(a, -1, 1)), None

            return jax.lax.scan(body, s, jax.random.split(k_steps, steps))[0]

        return rollout

    # ... and the trainer's path with MJX's contacts off and the closed-form capsule
    # test (EnvConfig.contacts = "analytic"), from the same starts (its Data holds no
    # contact slots, so the states are its own): MJX stepping the drone alone (the
    # default physics_model) and the whole model
    analytic = AutoReset(make(env.scenario.name, "mamdani", contacts="analytic"))
    a_state = jax.jit(jax.vmap(analytic.reset))(keys)
    full = AutoReset(
        make(env.scenario.name, "mamdani", contacts="analytic", physics_model="full")
    )
    f_state = jax.jit(jax.vmap(full.reset))(keys)
    for name, per_rollout, rollout_env, start in (
        ("env_step", True, train_env, state),
        ("env_step_reset_every_step", False, train_env, state),
        ("env_step_analytic", True, analytic, a_state),
        ("env_step_analytic_full", True, full, f_state),
    ):
        fn = env_rollout(per_rollout, rollout_env)
        t = _best_time(
            lambda fn=fn, start=start: fn(start, jax.random.PRNGKey(1)), repeats
        )
        results[name] = {
            "s_per_step": t / steps,
            "env_steps_per_s": num_envs * steps / t,
        }
    results["ratio_analytic_to_mjx_contacts"] = (
        results["env_step_analytic"]["env_steps_per_s"]
        / results["env_step"]["env_steps_per_s"]
    )
    results["ratio_drone_model_to_full"] = (
        results["env_step_analytic"]["env_steps_per_s"]
        / results["env_step_analytic_full"]["env_steps_per_s"]
    )
    mjx_rate = results["mjx_step"]["env_steps_per_s"]
    results["ratio_env_to_mjx"] = results["env_step"]["env_steps_per_s"] / mjx_rate
    results["ratio_env_reset_every_step_to_mjx"] = (
        results["env_step_reset_every_step"]["env_steps_per_s"] / mjx_rate
    )


def _fuzzy_timings(results, num_envs, steps, repeats, log) -> None:
    """3. fuzzy r_vd, Mamdani and Sugeno, at the env's batch size, into results; a
    scan of ``steps`` calls amortises launch latency the way the env's own scan does."""
    from fars_jax.fuzzy import vd_reward

    d = jax.random.uniform(jax.random.PRNGKey(2), (num_envs,), maxval=6.0)
    v = jax.random.uniform(jax.random.PRNGKey(3), (num_envs,), maxval=8.0)
    for method in ("mamdani", "sugeno"):

        @jax.jit
        def fuzzy_scan(d, v, method=method):
            def body(acc, i):
                return acc + vd_reward(d + 1e-3 * i, v, method=method), None

            return jax.lax.scan(body, jnp.zeros_like(d), jnp.arange(steps))[0]

        t = _best_time(lambda: fuzzy_scan(d, v), repeats)
        results[f"fuzzy_{method}"] = {"s_per_call": t / steps}
        if "mjx_step" in results:
            results[f"fuzzy_{method}"]["fraction_of_mjx_step"] = (t / steps) / results[
                "mjx_step"
            ]["s_per_step"]
        log(f"fuzzy {method} {t / steps * 1e3:.4f} ms/call")


def _bench_runs(trainer, num_runs: int):
    """``num_runs`` fresh run states, the formulations in turn (a fixed key)."""
    from fars_jax.env import REWARDS

    rkeys = jax.random.split(jax.random.PRNGKey(4), num_runs)
    ridx = jnp.arange(num_runs, dtype=jnp.int32) % len(REWARDS)
    return trainer.init_runs(rkeys, ridx)


def _iteration_timing(
    trainer, states, iterations: int, repeats: int, profile_dir: str | None = None
) -> tuple[float, float]:
    """(seconds an iteration, compile seconds) of ``trainer.run_chunk`` over
    ``states``, best of ``repeats`` chunks of ``iterations``; with ``profile_dir``,
    one more chunk call is traced there."""
    chunk, compile_s = _timed_compile(trainer.run_chunk, states, iterations)
    t_chunk = _best_time(lambda: chunk(states), repeats)
    if profile_dir is not None:
        with jax.profiler.trace(profile_dir, create_perfetto_trace=True):
            jax.block_until_ready(chunk(states))
    return t_chunk / iterations, compile_s


def _rate_timings(
    cfg, scenario: str, contacts: str, runs: int, iterations: int, repeats: int
) -> dict:
    """End-to-end iterations of ``runs`` vmapped runs at each of RATE_DECIMATIONS,
    the same program otherwise. A decimation-2 iteration flies twice the seconds
    (``horizon`` decisions, each held for two physics steps), so its cost per second
    flown is half its cost per iteration."""
    from fars_jax.env import AutoReset, make
    from fars_jax.ppo.train import Trainer

    out: dict[str, Any] = {"runs": runs, "contacts": contacts}
    for dec in RATE_DECIMATIONS:
        env = make(scenario, "mamdani", contacts=contacts, decimation=dec)
        trainer = Trainer(cfg, env, train_wrapper=AutoReset)
        per_iter, compile_s = _iteration_timing(
            trainer, _bench_runs(trainer, runs), iterations, repeats
        )
        out[f"decimation_{dec}"] = {
            "iteration_s": per_iter,
            "chunk_compile_s": compile_s,
            "control_hz": 1.0 / env.dt,
            "seconds_flown_per_iteration": runs * cfg.batch_size * env.dt,
        }
    one, two = out["decimation_1"], out["decimation_2"]
    out["ratio_iteration_2_to_1"] = two["iteration_s"] / one["iteration_s"]
    out["ratio_second_flown_2_to_1"] = (
        two["iteration_s"] / two["seconds_flown_per_iteration"]
    ) / (one["iteration_s"] / one["seconds_flown_per_iteration"])
    return out


def _ppo_timings(
    trainer, num_runs: int, iterations: int, repeats: int, profile_dir: str | None
) -> dict:
    """Update alone, rollout alone and whole chunks of ``num_runs`` vmapped runs;
    with ``profile_dir``, one more chunk call is traced there."""
    cfg = trainer.config
    states = _bench_runs(trainer, num_runs)

    def rollout_only(s):
        return trainer._rollout(s, s.key)[3]

    roll = jax.jit(jax.vmap(rollout_only))
    data = jax.block_until_ready(roll(states))
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 1, 2), data)  # [R, N, T]

    def timed_update(tr) -> float:
        update = jax.jit(jax.vmap(lambda s, dd: tr._update(s, dd, s.key)[:3]))
        return _best_time(lambda: update(states, data), repeats)

    t_update = timed_update(trainer)
    # The same update with Brax's loss as is (GAE as a horizon-trip lax.scan)
    other = "brax_scan" if cfg.gae != "brax_scan" else "prefix_scan"
    t_other = timed_update(
        type(trainer)(
            dataclasses.replace(cfg, gae=other), trainer.env, trainer.train_wrapper
        )
    )
    t_roll = _best_time(lambda: roll(states), repeats)
    per_iter, compile_s = _iteration_timing(
        trainer, states, iterations, repeats, profile_dir
    )
    samples = num_runs * cfg.batch_size
    floor = t_roll + t_update
    return {
        "runs": num_runs,
        "update_s": t_update,
        "update_samples_per_s": samples / t_update,
        "gae": cfg.gae,
        f"update_s_gae_{other}": t_other,
        "rollout_s": t_roll,
        "iteration_s": per_iter,
        "end_to_end_env_steps_per_s": samples / per_iter,
        "floor_s": floor,
        "ratio_end_to_end_to_floor": floor / per_iter,
        "chunk_compile_s": compile_s,
        "projected_paper_run_s": per_iter * 400,
    }


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "?"


def format_results(r: dict[str, Any]) -> str:
    m = r["meta"]
    lines = [
        f"device: {m['device']} ({m['backend']}), jax {m['jax']}, mujoco-mjx "
        f"{m['mujoco_mjx']}, mujoco {m['mujoco']}, brax {m['brax']}",
        f"{m['num_envs']} envs, horizon {m['horizon']}, scenario {m['scenario']}",
        "",
    ]
    if "mjx_step" in r:
        lines += [
            f"mjx.step rollout     {r['mjx_step']['env_steps_per_s'] / 1e6:8.3f} "
            "M env-steps/s"
            f"  ({r['mjx_step']['s_per_step'] * 1e3:.3f} ms/step)",
            f"env.step rollout     {r['env_step']['env_steps_per_s'] / 1e6:8.3f} "
            "M env-steps/s"
            f"  ({r['env_step']['s_per_step'] * 1e3:.3f} ms/step)",
            f"  ratio env.step / mjx.step = {r['ratio_env_to_mjx']:.2f}",
            "env.step, analytic   "
            f"{r['env_step_analytic']['env_steps_per_s'] / 1e6:8.3f} M env-steps/s"
            f"  (x{r['ratio_analytic_to_mjx_contacts']:.2f} of env.step; "
            "contacts=analytic)",
            "  the whole model   "
            f"{r['env_step_analytic_full']['env_steps_per_s'] / 1e6:8.3f} M env-steps/s"
            f"  (the drone alone x{r['ratio_drone_model_to_full']:.2f}; "
            "physics_model=full)",
            "env.step, reset every "
            f"step {r['env_step_reset_every_step']['env_steps_per_s'] / 1e6:8.3f} "
            "M env-steps/s"
            f"  (ratio {r['ratio_env_reset_every_step_to_mjx']:.2f}; Brax-API"
            " AutoReset.step)",
        ]
    for method in ("mamdani", "sugeno"):
        f = r.get(f"fuzzy_{method}")
        if f is None:
            continue
        share = f.get("fraction_of_mjx_step")
        lines.append(
            f"fuzzy r_vd {method:<8}  {f['s_per_call'] * 1e3:8.4f} ms/call"
            + ("" if share is None else f" = {share:.2%} of one mjx.step")
        )
    for key in sorted(k for k in r if k.startswith("ppo_")):
        p = r[key]
        lines += [
            f"PPO, {p['runs']} run(s) vmapped:",
            f"  update               {p['update_s'] * 1e3:8.1f} ms/iter "
            f"({p['update_samples_per_s'] / 1e6:.2f} M samples/s)",
            *(
                f"  update, gae={k[len('update_s_gae_') :]:<11} {v * 1e3:8.1f} ms/iter"
                f" (the line above: gae={p.get('gae', '?')})"
                for k, v in p.items()
                if k.startswith("update_s_gae_")
            ),
            f"  rollout              {p['rollout_s'] * 1e3:8.1f} ms/iter",
            f"  end-to-end iteration {p['iteration_s'] * 1e3:8.1f} ms/iter "
            f"({p['end_to_end_env_steps_per_s'] / 1e6:.2f} M env-steps/s)",
            f"  floor / end-to-end = {p['ratio_end_to_end_to_floor']:.2f};"
            f" chunk compile {p['chunk_compile_s']:.1f}s;"
            f" 400 iterations would take {p['projected_paper_run_s']:.1f}s",
        ]
    rate = r.get("rate")
    if rate is not None:
        lines.append(f"PPO, {rate['runs']} run(s), by control rate:")
        for dec in RATE_DECIMATIONS:
            d = rate[f"decimation_{dec}"]
            lines.append(
                f"  decimation {dec} ({d['control_hz']:3.0f} Hz) "
                f"{d['iteration_s'] * 1e3:8.1f} ms/iter, compile "
                f"{d['chunk_compile_s']:.1f}s"
            )
        lines.append(
            f"  decimation 2 / 1: x{rate['ratio_iteration_2_to_1']:.2f} an iteration,"
            f" x{rate['ratio_second_flown_2_to_1']:.2f} a second flown"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    from fars_jax.env.racing import CONTACT_MODELS, EnvConfig

    p = argparse.ArgumentParser(
        prog="python -m fars_jax.bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="easy", choices=["easy", "medium", "hard"])
    p.add_argument("--num-envs", type=int, default=2048)
    p.add_argument("--horizon", type=int, default=128)
    p.add_argument(
        "--runs", type=int, default=15, help="runs vmapped in the sweep test"
    )
    p.add_argument(
        "--ppo-runs",
        default=None,
        metavar="N[,N...]",
        help="the run counts the ppo section times (default: 1 and --runs); "
        "--profile traces the smallest",
    )
    p.add_argument(
        "--iterations", type=int, default=5, help="iterations per timed chunk"
    )
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument(
        "--quick",
        action="store_true",
        help="CPU-sized: 64 envs, horizon 16, 3 runs, 2 iterations",
    )
    p.add_argument(
        "--sections",
        default=",".join(DEFAULT_SECTIONS),
        help=f"comma-separated subset of {','.join(SECTIONS)} (default: "
        f"{','.join(DEFAULT_SECTIONS)})",
    )
    p.add_argument("--out", default=None, help="also write the results as JSON here")
    p.add_argument(
        "--profile",
        default=None,
        metavar="DIR",
        help="trace one timed chunk of the ppo section's smallest run count (1 by "
        "default) into DIR (jax.profiler; "
        "summarise with python -m fars_jax.trace_summary DIR)",
    )
    p.add_argument(
        "--contacts",
        default=EnvConfig().contacts,
        choices=list(CONTACT_MODELS),
        help="EnvConfig.contacts of the ppo and rate sections (the step section "
        "times both)",
    )
    a = p.parse_args(argv)
    sections = tuple(x for x in a.sections.split(",") if x)
    try:
        check_sections(sections)
    except ValueError as err:
        p.error(f"--sections: {err}")
    if a.profile and "ppo" not in sections:
        p.error("--profile traces a PPO chunk: add ppo to --sections")
    if a.quick:
        a.num_envs, a.horizon, a.runs, a.iterations, a.repeats = 64, 16, 3, 2, 2
    for name in ("num_envs", "horizon", "runs", "iterations", "repeats"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    ppo_runs = None
    if a.ppo_runs is not None:
        try:
            ppo_runs = tuple(int(x) for x in a.ppo_runs.split(",") if x.strip())
        except ValueError:
            ppo_runs = ()
        if not ppo_runs or min(ppo_runs) < 1:
            p.error(f"--ppo-runs {a.ppo_runs!r}: expected run counts >= 1, e.g. 1,45")

    def log(line: str) -> None:  # partial results survive a cut-short benchmark
        print(f"bench: {line}", file=sys.stderr, flush=True)

    r = run(
        a.scenario, a.num_envs, a.horizon, a.runs, a.iterations, a.repeats, log,
        sections, a.profile, a.contacts, ppo_runs,
    )  # fmt: skip
    text = format_results(r)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(r, f, indent=2)
        print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
