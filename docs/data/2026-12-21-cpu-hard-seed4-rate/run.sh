# Hard seed 4 (a fifth Hard seed), every formulation, cpu preset, analytic contacts:
# the held action (50 Hz with 100 Hz's horizons in seconds) beside the 100 Hz
# defaults, each to 650 then 800 iterations (--from), run ONE AT A TIME; each
# checkpoint evaluated on the same 256 fresh Hard tracks with mode and samples.
# Code: the commit in code.txt, on PYTHONPATH (src/).
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
export PYTHONPATH=/tmp/scr7/src
COMMON="--preset cpu --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 4 --iterations 650 --env contacts=analytic --no-progress"
HELD="--env decimation=2 --set discount=0.98 --set gae_lambda=0.9025"
mkdir -p held 100hz
$PY -c "$T" $COMMON $HELD --out held/run650 > held/train_650.log 2>&1
$PY -c "$E" held/run650 --episodes 256 --policy mode,sample > held/eval_650.log 2>&1
$PY -c "$T" $COMMON --out 100hz/run650 > 100hz/train_650.log 2>&1
$PY -c "$E" 100hz/run650 --episodes 256 --policy mode,sample > 100hz/eval_650.log 2>&1
for v in held 100hz; do
  $PY -c "$T" --from $v/run650 --out $v/run800 --iterations 800 --no-progress > $v/train_800.log 2>&1
  $PY -c "$E" $v/run800 --episodes 256 --policy mode,sample > $v/eval_800.log 2>&1
done
echo done > DONE
