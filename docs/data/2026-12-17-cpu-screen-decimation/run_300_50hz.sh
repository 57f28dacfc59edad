export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
P=/work/main/.venv/bin/python
$P -m fars_jax.ppo.cli --from dec2 --iterations 300 --out dec2_300 --no-progress > train_dec2_300.log 2>&1
$P -c "from fars_jax.ppo.cli import eval_main; eval_main()" dec2_300 --episodes 256 > eval_dec2_300.log 2>&1
touch done3
