# both programs continued from 450 to 600 iterations side by side (fars-train --from),
# then evaluated as before (mode and samples, the same 256 Medium tracks). Run in /tmp/mrate.
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
train() { $P -c "import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))" "$@"; }
evalr() { $P -c "import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))" "$@"; }
more() {
  train --from $1-450 --iterations 600 --out $1-600 --no-progress > train_$1-600.log 2>&1
  evalr $1-600 --episodes 256 > eval_$1-600.log 2>&1
  evalr $1-600 --episodes 256 --policy sample >> eval_$1-600.log 2>&1
}
more 50hz & more 100hz & wait
touch done600
