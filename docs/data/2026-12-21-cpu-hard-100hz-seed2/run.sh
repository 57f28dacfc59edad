# Hard, 100 Hz defaults (the held action's control), every formulation,
# seed 2 (the held action's seed-2 control), cpu preset, 400 iterations then --from to
# 650, 800 and 1300 (the held action's 400 and 650 in seconds flown), analytic
# contacts; each checkpoint evaluated on the same 256 fresh Hard tracks with mode and
# samples.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --preset cpu --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 2 --iterations 400 \
  --env contacts=analytic \
  --out run --no-progress > train_400.log 2>&1
$PY -c "$E" run --episodes 256 --policy mode,sample > eval_400.log 2>&1
$PY -c "$T" --from run --out run650 --iterations 650 --no-progress > train_650.log 2>&1
$PY -c "$E" run650 --episodes 256 --policy mode,sample > eval_650.log 2>&1
$PY -c "$T" --from run650 --out run800 --iterations 800 --no-progress > train_800.log 2>&1
$PY -c "$E" run800 --episodes 256 --policy mode,sample > eval_800.log 2>&1
$PY -c "$T" --from run800 --out run1300 --iterations 1300 --no-progress > train_1300.log 2>&1
$PY -c "$E" run1300 --episodes 256 --policy mode,sample > eval_1300.log 2>&1
