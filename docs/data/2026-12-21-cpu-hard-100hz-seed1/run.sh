# Hard, 100 Hz defaults, every formulation, seed 1 (the held action's seed-1 control at
# equal seconds flown: 100 Hz at 1300 and 1600 = the held action at 650 and 800), cpu
# preset, 1300 iterations then --from to 1600, analytic contacts; each checkpoint
# evaluated on the same 256 fresh Hard tracks with mode and samples.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --preset cpu --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 1 --iterations 1300 \
  --env contacts=analytic --out run --no-progress > train_1300.log 2>&1
$PY -c "$E" run --episodes 256 --policy mode,sample > eval_1300.log 2>&1
$PY -c "$T" --from run --out run1600 --iterations 1600 --no-progress > train_1600.log 2>&1
$PY -c "$E" run1600 --episodes 256 --policy mode,sample > eval_1600.log 2>&1
