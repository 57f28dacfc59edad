# Hard seed 5: the two runs that did not lap at 800 iterations continued alone to
# 1300 (--from with --rewards selects the run): the held action's Mamdani run
# (0.0%, 1.44 gates) and 100 Hz's Sugeno run (0.0%, 1.53 gates); each evaluated on
# the same 256 tracks, mode and samples. Code: code3.txt (the first with --from --rewards), on PYTHONPATH (src2/).
set -e
cd /tmp/scr8
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
export PYTHONPATH=/tmp/scr8/src2
$PY -c "$T" --from seed5/held/run800 --rewards mamdani --seeds 5 --out seed5/held/run1300_mamdani --iterations 1300 --no-progress > seed5/held/train_1300_mamdani.log 2>&1
$PY -c "$E" seed5/held/run1300_mamdani --episodes 256 --policy mode,sample > seed5/held/eval_1300_mamdani.log 2>&1
$PY -c "$T" --from seed5/100hz/run800 --rewards sugeno --seeds 5 --out seed5/100hz/run1300_sugeno --iterations 1300 --no-progress > seed5/100hz/train_1300_sugeno.log 2>&1
$PY -c "$E" seed5/100hz/run1300_sugeno --episodes 256 --policy mode,sample > seed5/100hz/eval_1300_sugeno.log 2>&1
echo done > DONE3
