"""What the fuzzy reward pays a drone for braking before a gate, with and without
the floor on its distance input (`RewardWeights.vd_floor`): the default rule table
("monotone"), R(d, v) on a grid, and the progress payment's difference
``vd_progress * (R(d, v_slow) - R(d, v_fast)) * 0.5 m`` for the last half metre
(d = 0.25 m, read as max(d, floor)) at the speeds Hard's policies fly there
(docs/data/2026-12-23-gpu-h200-study-average/replay/speed_profile.md), beside the
gate bonus.

    python docs/data/2026-12-24-cpu-fuzzy-braking-pay/pay.py > pay.md
"""

from __future__ import annotations

import functools

import jax.numpy as jnp

from fars_jax.env.racing import make_config
from fars_jax.fuzzy.reward import VD_METHODS, vd_reward, vd_spec
from fars_jax.fuzzy.spec import system_from_spec

DISTANCES = (0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.5)  # m
SPEEDS = (1.0, 2.0, 3.0, 3.5, 4.5)  # m/s
BRAKES = ((3.7, 3.2), (4.5, 3.0), (4.5, 2.0))  # (from, to) m/s
FLOORS = (0.0, 1.0)  # m
LAST = 0.25  # m: the middle of the last half metre


def r_vd(method: str, system, d: float, v: float) -> float:
    """R at distance d (m) and speed v (m/s)."""
    return float(vd_reward(jnp.float32(d), jnp.float32(v), method, system))


def main() -> None:
    config = make_config()
    weights, rules = config.weights, config.rules
    print(f"# The fuzzy reward's pay for braking (rules {rules!r}, vd_progress "
          f"{weights.vd_progress:g}, gate bonus {weights.gate:g})")  # fmt: skip
    for method in VD_METHODS:
        system = system_from_spec(vd_spec(method, rules=rules))
        r = functools.partial(r_vd, method, system)

        print(f"\n## {method}: R(d, v)\n")
        print("| d (m) | " + " | ".join(f"{v:g} m/s" for v in SPEEDS) + " |")
        print("|---|" + "---|" * len(SPEEDS))
        for d in DISTANCES:
            print(f"| {d:g} | " + " | ".join(f"{r(d, v):.3f}" for v in SPEEDS) + " |")
        print(f"\n{method}: what braking in the last half metre pays (vd_progress x "
              "the change of R x 0.5 m), per gate:\n")  # fmt: skip
        print("| braking | " + " | ".join(f"floor {f:g} m" for f in FLOORS) + " |")
        print("|---|" + "---|" * len(FLOORS))
        for fast, slow in BRAKES:
            d = [max(LAST, f) for f in FLOORS]
            pays = [weights.vd_progress * 0.5 * (r(x, slow) - r(x, fast)) for x in d]
            cells = " | ".join(f"{p:.3f}" for p in pays)
            print(f"| {fast:g} -> {slow:g} m/s | {cells} |")


if __name__ == "__main__":
    main()
