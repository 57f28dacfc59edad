# The held action to 1300 iterations: 100 Hz's 1300 at equal iterations (Sugeno: slow
# or stuck?); after run3.sh. The evaluation ran with the working tree on PYTHONPATH
# (the .venv holds e0e7410, whose fars-eval takes one --policy; its training code,
# fars_jax/env and fars_jax/ppo/train.py, is that of 2ce8626 and of this commit).
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --from held/run1000 --out held/run1300 --iterations 1300 --no-progress > held/train_1300.log 2>&1
PYTHONPATH=/work/main $PY -c "$E" held/run1300 --episodes 256 --policy mode,sample > held/eval_1300.log 2>&1
echo done > DONE4
