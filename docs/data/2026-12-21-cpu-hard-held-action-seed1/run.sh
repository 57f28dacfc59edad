# Hard, 50 Hz (--env decimation=2) with 100 Hz's horizons in seconds (discount 0.98,
# GAE lambda 0.9025), seed 1, every formulation, the cpu preset, 400 iterations, then
# --from to 650 (the 50 Hz defaults' seed-1 checkpoint, docs/data/2026-12-18-cpu-hard-50hz-seed1)
# and to 800; each evaluated with its mode and samples on the same 256 Hard tracks.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 1 --preset cpu --iterations 400 \
  --set discount=0.98 --set gae_lambda=0.9025 --env contacts=analytic --env decimation=2 --out run --no-progress > train_400.log 2>&1
$PY -c "$E" run --episodes 256 --policy mode,sample > eval_400.log 2>&1
$PY -c "$T" --from run --out run650 --iterations 650 --no-progress > train_650.log 2>&1
$PY -c "$E" run650 --episodes 256 --policy mode,sample > eval_650.log 2>&1
$PY -c "$T" --from run650 --out run800 --iterations 800 --no-progress > train_800.log 2>&1
$PY -c "$E" run800 --episodes 256 --policy mode,sample > eval_800.log 2>&1
