export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
$P -m fars_jax.ppo.cli --from dec1 --iterations 300 --out dec1_300 --no-progress > train_dec1_300.log 2>&1
$P -c "from fars_jax.ppo.cli import eval_main; eval_main()" dec1_300 --episodes 256 > eval_dec1_300.log 2>&1
touch done2
