# Hard, 100 Hz, discount 0.995 (the 2 s horizon that 50 Hz's 0.99 has), seed 0, every
# formulation, the cpu preset, 400 iterations then --from to 800; controls: the 100 Hz
# and 50 Hz runs of docs/data/2026-12-17-cpu-hard-50hz and 2026-12-18-cpu-hard-fuzzy-50hz.
set -e
T='import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))'
E='import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))'
PY=/work/main/.venv/bin/python
$PY -c "$T" --scenario hard --rewards nonfuzzy,mamdani,sugeno --seeds 0 --preset cpu --iterations 400 \
  --set discount=0.995 --env contacts=analytic --out run > train_400.log 2>&1
$PY -c "$T" --from run --out run800 --iterations 800 > train_800.log 2>&1
$PY -c "$E" run800 --episodes 256
$PY -c "$E" run800 --episodes 256 --policy sample
