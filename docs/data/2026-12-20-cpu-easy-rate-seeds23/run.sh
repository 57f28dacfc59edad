# Easy, 50 Hz vs 100 Hz, all three formulations x seeds 2, 3 (two programs: decimation
# is static), cpu preset, 300 iterations, analytic contacts; each run evaluated on the
# same 256 fresh Easy tracks with its mode and its sampled actions. Run in /tmp/erate.
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
train() { $P -c "import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))" "$@"; }
evalr() { $P -c "import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))" "$@"; }
for rate in 50hz 100hz; do
  dec=""; [ $rate = 50hz ] && dec="--env decimation=2"
  [ -f $rate/train.done ] || { train --preset cpu --scenario easy --rewards nonfuzzy,mamdani,sugeno \
    --seeds 2,3 --iterations 300 --env contacts=analytic $dec --out $rate --no-progress \
    > train_$rate.log 2>&1 && touch $rate/train.done; }
  evalr $rate --episodes 256 > eval_$rate.log 2>&1
  evalr $rate --episodes 256 --policy sample >> eval_$rate.log 2>&1
done
touch done
