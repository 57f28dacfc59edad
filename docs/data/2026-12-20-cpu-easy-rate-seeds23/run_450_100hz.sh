# the 100 Hz program continued from 300 to 450 iterations (fars-train --from), then
# evaluated as before (mode and samples, the same 256 Easy tracks). Run in /tmp/erate.
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
train() { $P -c "import sys;from fars_jax.ppo.cli import train_main as m;sys.exit(m(sys.argv[1:]))" "$@"; }
evalr() { $P -c "import sys;from fars_jax.ppo.cli import eval_main as m;sys.exit(m(sys.argv[1:]))" "$@"; }
train --from 100hz --iterations 450 --out 100hz-450 --no-progress > train_100hz-450.log 2>&1
evalr 100hz-450 --episodes 256 > eval_100hz-450.log 2>&1
evalr 100hz-450 --episodes 256 --policy sample >> eval_100hz-450.log 2>&1
touch done450_100
