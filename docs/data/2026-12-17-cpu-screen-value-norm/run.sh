export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
cd "$(dirname "$0")"  # ran in /tmp/vn
# is the 12-17 100 Hz baseline still this code's? its first 10 iterations again
$P -m fars_jax.ppo.cli --scenario easy --rewards nonfuzzy,mamdani --seeds 0,1 --preset cpu --env contacts=analytic --iterations 10 --out check --no-progress > train_check.log 2>&1
$P -m fars_jax.ppo.cli --scenario easy --rewards nonfuzzy,mamdani --seeds 0,1 --preset cpu --env contacts=analytic --set value_normalization=true --out vn --no-progress > train_vn.log 2>&1
$P -c "from fars_jax.ppo.cli import eval_main; eval_main()" vn --episodes 256 > eval_vn.log 2>&1
$P -m fars_jax.ppo.cli --from vn --iterations 300 --out vn_300 --no-progress > train_vn_300.log 2>&1
$P -c "from fars_jax.ppo.cli import eval_main; eval_main()" vn_300 --episodes 256 > eval_vn_300.log 2>&1
touch done
