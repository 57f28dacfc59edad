# Hard seed 3 (a fourth Hard seed), every formulation, cpu preset, analytic contacts:
# the held action (50 Hz with 100 Hz's horizons in seconds) to 400 and 650 iterations
# beside the 100 Hz defaults to 400, 650, 800 and 1300 (the held action's 400 and 650
# in seconds flown), run ONE AT A TIME so that each segment's timings.json is the
# machine's own (no other job); each checkpoint evaluated on the same 256 fresh Hard
# tracks with mode and samples.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
COMMON="--preset cpu --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 3 --iterations 400 --env contacts=analytic --no-progress"
HELD="--env decimation=2 --set discount=0.98 --set gae_lambda=0.9025"
mkdir -p held 100hz
$PY -c "$T" $COMMON $HELD --out held/run > held/train_400.log 2>&1
$PY -c "$E" held/run --episodes 256 --policy mode,sample > held/eval_400.log 2>&1
$PY -c "$T" $COMMON --out 100hz/run > 100hz/train_400.log 2>&1
$PY -c "$E" 100hz/run --episodes 256 --policy mode,sample > 100hz/eval_400.log 2>&1
$PY -c "$T" --from held/run --out held/run650 --iterations 650 --no-progress > held/train_650.log 2>&1
$PY -c "$E" held/run650 --episodes 256 --policy mode,sample > held/eval_650.log 2>&1
for it in 650 800 1300; do
  prev=$( [ $it = 650 ] && echo run || { [ $it = 800 ] && echo run650 || echo run800; } )
  $PY -c "$T" --from 100hz/$prev --out 100hz/run$it --iterations $it --no-progress > 100hz/train_$it.log 2>&1
  $PY -c "$E" 100hz/run$it --episodes 256 --policy mode,sample > 100hz/eval_$it.log 2>&1
done
echo done > DONE
