# The two programs of this folder (run from an empty folder; fars-train and fars-eval
# from `make install`, or python -c "from fars_jax.ppo.cli import train_main; ..." in
# a dev tree as it was run). DECIMATION=2: 50hz/; DECIMATION=1: 100hz/ (the default).
set -e
DECIMATION=${DECIMATION:-2}
fars-train --scenario hard --rewards mamdani,sugeno --seeds 0 --preset cpu --iterations 400 \
  --env decimation=$DECIMATION --env contacts=analytic --out run > train_400.log 2>&1
fars-train --from run --out run800 --iterations 800 > train_800.log 2>&1
fars-eval run800 --episodes 256                       # eval.json (the mode)
fars-eval run800 --episodes 256 --policy mean         # eval_mean.json
fars-eval run800 --episodes 256 --policy sample       # eval_sample.json
