# Hard, 50 Hz (--env decimation=2) with 100 Hz's discount and GAE horizons in seconds
# (discount 0.98 = 0.99^2, GAE lambda 0.9025 = 0.95^2), seed 0, every formulation, the
# cpu preset, 400 iterations then --from to 800; the complement of
# docs/data/2026-12-20-cpu-hard-horizon (100 Hz with 50 Hz's horizons).
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 0 --preset cpu --iterations 400 \
  --set discount=0.98 --set gae_lambda=0.9025 --env contacts=analytic --env decimation=2 --out run > train_400.log 2>&1
$PY -c "$E" run --episodes 256 --policy mode,sample > eval_400.log 2>&1
$PY -c "$T" --from run --out run800 --iterations 800 > train_800.log 2>&1
$PY -c "$E" run800 --episodes 256 --policy mode,sample > eval_800.log 2>&1
