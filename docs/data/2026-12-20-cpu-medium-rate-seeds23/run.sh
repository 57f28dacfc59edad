# Medium, 50 Hz vs 100 Hz, all three formulations x seeds 2, 3 (two programs: decimation
# is static, trained side by side), cpu preset, 300 iterations, analytic contacts; each
# run evaluated on the same 256 fresh Medium tracks with its mode and its sampled
# actions. Run in /tmp/mrate.
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
train() { $P -c "import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))" "$@"; }
evalr() { $P -c "import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))" "$@"; }
one() {
  rate=$1; dec=""; [ $rate = 50hz ] && dec="--env decimation=2"
  [ -f $rate/train.done ] || { train --preset cpu --scenario medium --rewards nonfuzzy,mamdani,sugeno \
    --seeds 2,3 --iterations 300 --env contacts=analytic $dec --out $rate --no-progress \
    > train_$rate.log 2>&1 && touch $rate/train.done; }
  evalr $rate --episodes 256 > eval_$rate.log 2>&1
  evalr $rate --episodes 256 --policy sample >> eval_$rate.log 2>&1
}
one 50hz & one 100hz & wait
touch done
