#!/usr/bin/env bash
# GPU readiness in one command (issue 18, item 5), meant to take under 10 minutes on one GPU:
#   1. the equivalence tests (parallel / sequential / one-step SSM and world-model paths, the
#      disk replay against the in-RAM one) with
#      XLA's default GPU matmul precision, i.e. TF32 on Ampere and newer;
#   2. python -m benchmarks.speed --gpu (the paper-size train step timings), into $OUT/speed;
#   3. a short learn of the cpu preset on MemoryLength-10 through the R2I face.
# Usage: bash benchmarks/gpu_check.sh [OUT]   (default OUT: /tmp/r2i_gpu_check)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-/tmp/r2i_gpu_check}"
mkdir -p "$OUT"
python -c 'import jax; d = jax.devices()[0]; print(d.platform, d.device_kind, jax.__version__)'
python -c 'import jax, sys; sys.exit(jax.default_backend() != "gpu")' \
    || { echo "gpu_check: JAX sees no GPU (install jax[cuda12])" >&2; exit 2; }

start=$SECONDS
timeout 240 python -m pytest -q -x -p no:cacheprovider \
    tests/test_ssm.py::test_forward_mode_matches_sequential \
    tests/test_ssm.py::test_stack_modes_agree \
    tests/test_ssm.py::test_stack_gradients_finite_and_modes_agree \
    tests/test_ssm.py::test_ssm_matmuls_are_full_precision_and_modes_agree_under_tf32_rounding \
    tests/test_world_model.py::test_parallel_observe_equals_stepped_acting_path \
    tests/test_replay_disk.py::test_disk_samples_equal_ram_across_chunk_borders_and_the_wrap \
    | tee "$OUT/tests.txt"
echo "gpu_check: equivalence tests done in $((SECONDS - start)) s"

start=$SECONDS
timeout 240 python -m benchmarks.speed --gpu --out "$OUT/speed" | tail -n 20
echo "gpu_check: benchmarks.speed --gpu done in $((SECONDS - start)) s"

start=$SECONDS
timeout 120 python - <<'EOF' | tee "$OUT/learn.txt"
import time

from r2i_agent import R2I

tick = time.perf_counter()
model = R2I("MemoryLength-10", preset="cpu", seed=0)
model.learn(1_000)
print(f"learn: 1000 env steps, {int(model.train_state.updates)} updates, "
      f"{time.perf_counter() - tick:.1f} s on {model.jax_device}")
EOF
echo "gpu_check: short learn done in $((SECONDS - start)) s"
