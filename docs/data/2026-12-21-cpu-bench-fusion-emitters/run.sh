# XLA:CPU fusion emitters on (default) vs off, the cpu preset's size, one process each
set -e
PY=/work/main/.venv/bin/python
A="-m fars_jax.bench --sections ppo --runs 3 --num-envs 256 --horizon 64 --iterations 2 --repeats 2 --scenario easy --contacts analytic"
for round in 1 2; do
JAX_PLATFORMS=cpu PYTHONPATH=/work/main $PY $A --out default_$round.json > default_$round.log 2>&1
XLA_FLAGS=--xla_cpu_use_fusion_emitters=false JAX_PLATFORMS=cpu PYTHONPATH=/work/main $PY $A --out classic_$round.json > classic_$round.log 2>&1
done
echo done > DONE
