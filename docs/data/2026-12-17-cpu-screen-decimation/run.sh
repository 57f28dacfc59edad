export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
for d in 1 2; do
  $P -m fars_jax.ppo.cli --scenario easy --rewards nonfuzzy,mamdani --seeds 0,1 --preset cpu --env contacts=analytic --env decimation=$d --out dec$d --no-progress > train_dec$d.log 2>&1
  $P -c "from fars_jax.ppo.cli import eval_main; eval_main()" dec$d --episodes 256 > eval_dec$d.log 2>&1
done
touch done
