# Continue run450 to 600 iterations, evaluated as before.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --from run450 --out run600 --iterations 600 --no-progress > train_600.log 2>&1
$PY -c "$E" run600 --episodes 256 --policy mode,sample > eval_600.log 2>&1
