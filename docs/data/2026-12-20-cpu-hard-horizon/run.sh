# Hard, 100 Hz, discount 0.995 and GAE lambda 0.975 (50 Hz's discount and GAE
# horizons in seconds), seed 0, every formulation, the cpu preset, 400 iterations then
# --from to 800; controls: docs/data/2026-12-17-cpu-hard-50hz, 2026-12-18-cpu-hard-fuzzy-50hz
# and 2026-12-20-cpu-hard-discount995 (the discount alone).
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 0 --preset cpu --iterations 400 \
  --set discount=0.995 --set gae_lambda=0.975 --env contacts=analytic --out run > train_400.log 2>&1
$PY -c "$E" run --episodes 256 --policy mode,sample > eval_400.log 2>&1
$PY -c "$T" --from run --out run800 --iterations 800 > train_800.log 2>&1
$PY -c "$E" run800 --episodes 256 --policy mode,sample > eval_800.log 2>&1
