# (1) Hard seed 4 at 100 Hz continued from 800 to 1300 and 1600 iterations: the held
#     action's seconds flown at 650 and 800 (equal-seconds control, docs/data/2026-12-21-cpu-hard-seed4-rate).
# (2) Hard seed 5 (a protocol seed), every formulation, both rates, 650 then 800 its.
# cpu preset, analytic contacts, one run at a time; every checkpoint evaluated on the
# same 256 fresh Hard tracks with mode and samples. Code: code.txt, on PYTHONPATH (src/).
set -e
cd /tmp/scr8
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
export PYTHONPATH=/tmp/scr8/src
mkdir -p seed4 seed5/held seed5/100hz
prev=seed4_100hz_run800
for n in 1300 1600; do
  $PY -c "$T" --from $prev --out seed4/run$n --iterations $n --no-progress > seed4/train_$n.log 2>&1
  $PY -c "$E" seed4/run$n --episodes 256 --policy mode,sample > seed4/eval_$n.log 2>&1
  prev=seed4/run$n
done
COMMON="--preset cpu --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 5 --iterations 650 --env contacts=analytic --no-progress"
HELD="--env decimation=2 --set discount=0.98 --set gae_lambda=0.9025"
$PY -c "$T" $COMMON $HELD --out seed5/held/run650 > seed5/held/train_650.log 2>&1
$PY -c "$E" seed5/held/run650 --episodes 256 --policy mode,sample > seed5/held/eval_650.log 2>&1
$PY -c "$T" $COMMON --out seed5/100hz/run650 > seed5/100hz/train_650.log 2>&1
$PY -c "$E" seed5/100hz/run650 --episodes 256 --policy mode,sample > seed5/100hz/eval_650.log 2>&1
for v in held 100hz; do
  $PY -c "$T" --from seed5/$v/run650 --out seed5/$v/run800 --iterations 800 --no-progress > seed5/$v/train_800.log 2>&1
  $PY -c "$E" seed5/$v/run800 --episodes 256 --policy mode,sample > seed5/$v/eval_800.log 2>&1
done
echo done > DONE
