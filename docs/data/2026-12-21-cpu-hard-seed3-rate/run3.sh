# The held action to 1000 iterations: about 100 Hz's 1300 in CPU time (1.29-1.39x an
# iteration); after run2.sh.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --from held/run800 --out held/run1000 --iterations 1000 --no-progress > held/train_1000.log 2>&1
$PY -c "$E" held/run1000 --episodes 256 --policy mode,sample > held/eval_1000.log 2>&1
echo done > DONE3
