export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
cd "$(dirname "$0")"  # ran in /tmp/ent
$P -m fars_jax.ppo.cli --scenario easy --rewards nonfuzzy,mamdani --seeds 0,1 --preset cpu --env contacts=analytic --set entropy_cost=0 --out ent0 --no-progress > train_ent0.log 2>&1
$P -c "from fars_jax.ppo.cli import eval_main; eval_main()" ent0 --episodes 256 > eval_ent0.log 2>&1
$P -m fars_jax.ppo.cli --from ent0 --iterations 300 --out ent0_300 --no-progress > train_ent0_300.log 2>&1
$P -c "from fars_jax.ppo.cli import eval_main; eval_main()" ent0_300 --episodes 256 > eval_ent0_300.log 2>&1
touch done
