# The pair at the held action's 800 iterations: held action to 800, 100 Hz to 1600
# (800's seconds flown), same evaluation; after run.sh.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --from held/run650 --out held/run800 --iterations 800 --no-progress > held/train_800.log 2>&1
$PY -c "$E" held/run800 --episodes 256 --policy mode,sample > held/eval_800.log 2>&1
$PY -c "$T" --from 100hz/run1300 --out 100hz/run1600 --iterations 1600 --no-progress > 100hz/train_1600.log 2>&1
$PY -c "$E" 100hz/run1600 --episodes 256 --policy mode,sample > 100hz/eval_1600.log 2>&1
echo done > DONE2
