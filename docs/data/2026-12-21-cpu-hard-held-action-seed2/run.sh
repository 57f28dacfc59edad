# Hard, held action (50 Hz with 100 Hz's horizons in seconds), every formulation,
# seed 2 (a third Hard seed), cpu preset, 400 iterations then --from to 650, analytic
# contacts; each checkpoint evaluated on the same 256 fresh Hard tracks with mode and
# samples.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --preset cpu --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 2 --iterations 400 \
  --env contacts=analytic --env decimation=2 --set discount=0.98 --set gae_lambda=0.9025 \
  --out run --no-progress > train_400.log 2>&1
$PY -c "$E" run --episodes 256 --policy mode,sample > eval_400.log 2>&1
$PY -c "$T" --from run --out run650 --iterations 650 --no-progress > train_650.log 2>&1
$PY -c "$E" run650 --episodes 256 --policy mode,sample > eval_650.log 2>&1
