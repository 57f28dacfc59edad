"""Does a run's measured KL come from its update step? ``python -m fars_jax.ppo.kl_probe
RUN_DIR [--iteration N] [--runs all|I,J]``.

The KL-adaptive learning rate assumes the KL between the behaviour policy and the
updated one shrinks with the step size. This probe loads a checkpoint, collects one
rollout with it, and on one minibatch reports the KL (a) at the behaviour parameters
themselves, which should be ~4e-5 (Brax's KL adds ``log(1 + 1e-5)`` per action
dimension), and (b) after one Adam step at each of ``--lrs``, which should grow about
as lr squared once above (a). A KL that stays flat as lr falls, or is large at (a),
means something other than the step moves the policy
(docs/RESULTS_ARCHIVE_2026-12-13.md: the fuzzy runs
whose lr sat at ``lr_min`` with the KL above target).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from fars_jax.ppo.checkpoint import CheckpointError, select_run
from fars_jax.ppo.run import load_run

DEFAULT_LRS: tuple[float, ...] = (1e-6, 1e-5, 1e-4, 1e-3)


def _probe_fn(trainer: Any, lrs: Sequence[float], seed: int):
    """jit(state -> (kl at the behaviour parameters, policy std, kl after a step at
    each lr (L,))); one compilation serves every run of a folder."""
    cfg = trainer.config
    lr_array = jnp.asarray(lrs, jnp.float32)

    def probe(state):
        _, _, _, data, _, _ = trainer._rollout(state, jax.random.PRNGKey(seed))
        data, value_stats = trainer._update_batch(state, data)  # [N, T]
        batch = jax.tree_util.tree_map(lambda x: x[: cfg.minibatch_envs], data)
        key = jax.random.PRNGKey(seed + 1)
        hyper = trainer.hyper_now(state)  # as the run's next update has it

        def loss(params):
            return trainer._loss(
                params,
                state.normalizer,
                batch,
                key,
                hyper,
                value_stats,
                trainer.noise_scale_now(state),
            )

        (_, at_behaviour), grads = jax.value_and_grad(loss, has_aux=True)(state.params)
        updates, _ = trainer.optimizer.update(grads, state.opt_state, state.params)

        def kl_after(lr):
            moved = jax.tree_util.tree_map(
                lambda p, u: p - lr * u, state.params, updates
            )
            return loss(moved)[1]["kl_mean"]

        return (
            at_behaviour["kl_mean"],
            at_behaviour["policy_dist_mean_std"],
            jax.lax.map(kl_after, lr_array),
        )

    return jax.jit(probe)


def kl_probe(
    run_dir: Path,
    iteration: int | None = None,
    run_indices: Sequence[int] | None = None,
    lrs: Sequence[float] = DEFAULT_LRS,
    seed: int = 0,
    env: Any | None = None,
) -> list[dict[str, Any]]:
    """KL at the behaviour parameters and after one step at each lr in ``lrs``.

    For each run in ``run_indices`` (default: every run of the folder) returns
    ``{"iteration", "run", "learning_rate" (the run's), "policy_std", "kl_identical",
    "kl_after_step": {lr: kl}}``, on the first minibatch of a fresh rollout. ``env``
    replaces the folder's racing env (as in ``load_run``).

    Raises:
        ValueError: a run index outside the folder's runs.
    """
    loaded = load_run(run_dir, iteration, env, weights="last")  # the trained ones
    runs = loaded.spec.runs
    indices = range(len(runs)) if run_indices is None else run_indices
    for i in indices:
        if not 0 <= i < len(runs):
            names = ", ".join(
                f"{j}: {r['reward']}/seed{r['seed']}" for j, r in enumerate(runs)
            )
            raise ValueError(
                f"run index {i} out of range; the folder's runs are {names}"
            )
    probe = _probe_fn(loaded.trainer, lrs, seed)
    out = []
    for i in indices:
        state = select_run(loaded.states, i)
        kl0, std, kls = jax.device_get(probe(state))
        out.append(
            {
                "iteration": loaded.iteration,
                "run": runs[i],
                "learning_rate": float(state.learning_rate),
                "policy_std": float(std),
                "kl_identical": float(kl0),
                "kl_after_step": {
                    float(lr): float(k) for lr, k in zip(lrs, kls, strict=True)
                },
            }
        )
    return out


def format_probe(r: dict[str, Any]) -> str:
    lines = [
        f"run {r['run']['reward']}/seed{r['run']['seed']} at iteration {r['iteration']}"
        f" (its lr {r['learning_rate']:.2e}, policy std {r['policy_std']:.3f})",
        f"KL at the behaviour parameters  {r['kl_identical']:.3e}",
    ]
    lines += [
        f"KL after one step at lr {lr:.0e}  {kl:.3e}"
        for lr, kl in r["kl_after_step"].items()
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m fars_jax.ppo.kl_probe",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run_dir", type=Path, help="a fars-train folder")
    p.add_argument("--iteration", type=int, default=None, help="default: latest")
    p.add_argument(
        "--runs",
        default="all",
        help="comma-separated run indices in the folder's order, or all (default)",
    )
    p.add_argument(
        "--lrs",
        default=",".join(f"{x:g}" for x in DEFAULT_LRS),
        help="comma-separated step sizes (default: %(default)s)",
    )
    a = p.parse_args(argv)
    try:
        lrs = [float(x) for x in a.lrs.split(",") if x.strip()]
    except ValueError:
        p.error(f"--lrs: expected comma-separated numbers, got {a.lrs!r}")
    if not lrs or any(x <= 0 for x in lrs):
        p.error(f"--lrs: need positive step sizes, got {a.lrs!r}")
    runs = None
    if a.runs != "all":
        try:
            runs = [int(x) for x in a.runs.split(",") if x.strip()]
        except ValueError:
            p.error(f"--runs: expected all or comma-separated integers, got {a.runs!r}")
    if not (a.run_dir / "config.json").exists():
        p.error(f"{a.run_dir} is not a fars-train folder (no config.json)")
    try:
        results = kl_probe(a.run_dir, a.iteration, runs, lrs)
    except (CheckpointError, ValueError) as err:
        print(f"kl_probe: {err}", file=sys.stderr)
        return 2
    print("\n\n".join(format_probe(r) for r in results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
