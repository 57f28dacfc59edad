"""Pure-jnp fuzzy inference and the FARS velocity-distance reward r_vd.

Contract used by the environment::

    from fars_jax.fuzzy import vd_reward, VD_METHODS  # ("mamdani", "sugeno")
    r = vd_reward(distance_m, speed_mps, method="mamdani")  # any shape, in [0, 1]
"""

from fars_jax.fuzzy.defuzzify import (
    DEFUZZIFY_METHODS,
    bisector,
    centroid,
    defuzz,
    lom,
    mom,
    som,
)
from fars_jax.fuzzy.mamdani import aggregate, mamdani
from fars_jax.fuzzy.membership import (
    MF_NAMES,
    dsigmf,
    gauss2mf,
    gaussmf,
    gbellmf,
    left_shoulder,
    pimf,
    psigmf,
    right_shoulder,
    sigmf,
    smf,
    trapmf,
    trimf,
    zmf,
)
from fars_jax.fuzzy.operators import fuzzy_and, fuzzy_not, fuzzy_or, probsum, weighted
from fars_jax.fuzzy.reward import (
    DISTANCE_SCALE_M,
    RULE_TABLE,
    RULE_TABLES,
    SPEED_SCALE_MPS,
    VD_METHODS,
    vd_reward,
    vd_spec,
    vd_system,
)
from fars_jax.fuzzy.spec import spec_from_system, system_from_spec
from fars_jax.fuzzy.sugeno import sugeno
from fars_jax.fuzzy.system import (
    FuzzySystem,
    MamdaniSystem,
    Rules,
    SugenoSystem,
    Variable,
)

__all__ = [
    "DEFUZZIFY_METHODS",
    "DISTANCE_SCALE_M",
    "MF_NAMES",
    "RULE_TABLE",
    "RULE_TABLES",
    "SPEED_SCALE_MPS",
    "VD_METHODS",
    "FuzzySystem",
    "MamdaniSystem",
    "Rules",
    "SugenoSystem",
    "Variable",
    "aggregate",
    "bisector",
    "centroid",
    "defuzz",
    "dsigmf",
    "fuzzy_and",
    "fuzzy_not",
    "fuzzy_or",
    "gauss2mf",
    "gaussmf",
    "gbellmf",
    "left_shoulder",
    "lom",
    "mamdani",
    "mom",
    "pimf",
    "probsum",
    "psigmf",
    "right_shoulder",
    "sigmf",
    "smf",
    "som",
    "spec_from_system",
    "sugeno",
    "system_from_spec",
    "trapmf",
    "trimf",
    "vd_reward",
    "vd_spec",
    "vd_system",
    "weighted",
    "zmf",
]
