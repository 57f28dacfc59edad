"""Does a run's measured KL come from its update step? ``python -m fars_jax.ppo.kl_probe
RUN_DIR [--iteration N] [--run I]``.

The KL-adaptive learning rate assumes the KL between the behaviour policy and the
updated one shrinks with the step size. This probe loads a checkpoint, collects one
rollout with it, and on one minibatch reports the KL (a) at the behaviour parameters
themselves, which should be ~4e-5 (Brax's KL adds ``log(1 + 1e-5)`` per action
dimension), and (b) after one Adam step at each of ``--lrs``, which should grow about
as lr squared once above (a). A KL that stays flat as lr falls, or is large at (a),
means something other than the step moves the policy (docs/RESULTS.md: the fuzzy runs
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


def kl_probe(
    run_dir: Path,
    iteration: int | None = None,
    run_index: int = 0,
    lrs: Sequence[float] = DEFAULT_LRS,
    seed: int = 0,
    env: Any | None = None,
) -> dict[str, Any]:
    """KL at the behaviour parameters and after one step at each lr in ``lrs``.

    Returns ``{"iteration", "run", "learning_rate" (the run's), "policy_std",
    "kl_identical", "kl_after_step": {lr: kl}}`` for the first minibatch of a fresh
    rollout of run ``run_index`` of the folder. ``env`` replaces the folder's racing
    env (as in ``load_run``).

    Raises:
        ValueError: ``run_index`` outside the folder's runs.
    """
    loaded = load_run(run_dir, iteration, env)
    runs = loaded.spec.runs
    if not 0 <= run_index < len(runs):
        names = ", ".join(
            f"{i}: {r['reward']}/seed{r['seed']}" for i, r in enumerate(runs)
        )
        raise ValueError(
            f"run index {run_index} out of range; the folder's runs are {names}"
        )
    trainer = loaded.trainer
    state = select_run(loaded.states, run_index)
    cfg = trainer.config
    _, _, _, data, _, _ = jax.jit(trainer._rollout)(state, jax.random.PRNGKey(seed))
    data = trainer._bootstrap_truncation(state, data)
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)  # [N, T]
    batch = jax.tree_util.tree_map(lambda x: x[: cfg.minibatch_envs], data)
    key = jax.random.PRNGKey(seed + 1)

    def loss(params):
        return trainer._loss(params, state.normalizer, batch, key)

    metrics = jax.jit(lambda p: loss(p)[1])
    grads = jax.grad(lambda p: loss(p)[0])(state.params)
    updates, _ = trainer.optimizer.update(grads, state.opt_state, state.params)
    at_behaviour = metrics(state.params)
    after = {}
    for lr in lrs:
        moved = jax.tree_util.tree_map(
            lambda p, u, lr=lr: p - lr * u, state.params, updates
        )
        after[float(lr)] = float(metrics(moved)["kl_mean"])
    return {
        "iteration": loaded.iteration,
        "run": loaded.spec.runs[run_index],
        "learning_rate": float(state.learning_rate),
        "policy_std": float(at_behaviour["policy_dist_mean_std"]),
        "kl_identical": float(at_behaviour["kl_mean"]),
        "kl_after_step": after,
    }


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
    p.add_argument("--run", type=int, default=0, help="index of the run in the folder")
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
    if not (a.run_dir / "config.json").exists():
        p.error(f"{a.run_dir} is not a fars-train folder (no config.json)")
    try:
        r = kl_probe(a.run_dir, a.iteration, a.run, lrs)
    except (CheckpointError, ValueError) as err:
        print(f"kl_probe: {err}", file=sys.stderr)
        return 2
    print(format_probe(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
