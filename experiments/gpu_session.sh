#!/usr/bin/env bash
# One lent-GPU session, budgeted: the paper preset on Easy/Mamdani/seed 0 (+1000-episode
# eval), the benchmark, then as much of the Easy 3x5 sweep as the time left allows
# (SIGINT saves a checkpoint, so a cut-short sweep still evaluates). Results -> $OUT.
# Usage (from the repo root): OUT=/some/dir BUDGET_S=520 bash experiments/gpu_session.sh
set -u
OUT=${OUT:-results/gpu}; BUDGET_S=${BUDGET_S:-520}; mkdir -p "$OUT/single" "$OUT/sweep"
start=$(date +%s)
T="from fars_jax.ppo.cli import train_main; train_main()"
E="from fars_jax.ppo.cli import eval_main; eval_main()"
nvidia-smi --query-gpu=name,driver_version --format=csv 2>/dev/null
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
timeout -s INT "${SINGLE_S:-200}" python3 -c "$T" --scenario easy --reward mamdani \
  --seed 0 --out /tmp/single --no-progress 2>&1 \
  | grep -E "iteration [0-9]*[05]0/|done|rror|Trace|fars-train"
timeout 60 python3 -c "$E" /tmp/single --episodes 1000 2>&1 | grep -v warp | tail -4
cp /tmp/single/metrics.jsonl /tmp/single/eval.json /tmp/single/timings.json "$OUT/single/"
timeout -s INT "${BENCH_S:-130}" python3 -m fars_jax.bench --repeats 2 --iterations 3 \
  --out "$OUT/bench_gpu.json" 2>&1 | grep -v warp
left=$((BUDGET_S - $(date +%s) + start - 50))
echo "sweep budget ${left}s"
if [ "$left" -gt 60 ]; then
  timeout -s INT "$left" python3 -c "$T" --scenario easy --rewards nonfuzzy,mamdani,sugeno \
    --seeds 5,8,16,32,36 --out /tmp/sweep --no-progress 2>&1 \
    | grep -E "iteration [0-9]*0/|done|rror|Trace|fars-train"
  timeout 40 python3 -c "$E" /tmp/sweep --episodes 2000 2>&1 | grep -v warp | tail -20
  cp /tmp/sweep/metrics.jsonl /tmp/sweep/eval.json /tmp/sweep/timings.json "$OUT/sweep/"
fi
echo "session wall $(( $(date +%s) - start ))s"
