#!/usr/bin/env bash
# The GPU checks of rfmnet in one go (about 8 minutes on one H100-class GPU):
#   1. the CUDA tests (`pytest -m gpu tests`: the cuda cases of the tests that take `device`):
#      the Sinkhorn layer and a whole training step, same values as on CPU, no host syncs
#      (tests/fmap/test_fmap_lean.py, tests/lit/test_pinned_step.py); the batched heat-method
#      geodesics on the GPU equal the CPU's (tests/geometry/test_heat_geodesics.py);
#   2. the bench on the GPU: Sinkhorn op and training step at 5K and 20K vertices;
#   3. a short `python train.py trainer=gpu` run on the embedded humans, if data/HUMANS is there.
#
#   bash benchmarks/gpu_check.sh [OUTDIR]   # results in OUTDIR (default $OUT, else gpu_check)
#   bash benchmarks/gpu_check.sh fetch      # on a machine with internet: wheels into .whl/
#
# For a GPU machine without internet whose Python has PyTorch, Lightning, NumPy, SciPy and
# Matplotlib (a usual PyTorch image): run `fetch` where pip works, copy the checkout with its
# .whl/ (and data/HUMANS for step 3) over, and run the script there; it installs the wheels into
# a temporary folder, never into the machine's Python. Every step has its own time limit, and a
# failing step does not stop the next; the exit status is that of the CUDA tests.
set -uo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
WHEELS=.whl
# the dependencies that a PyTorch image usually lacks, at the versions tested here (2026-12)
NEEDED="hydra-core==1.3.8 omegaconf==2.3.1 antlr4-python3-runtime==4.9.3 potpourri3d==1.4.0
robust_laplacian==1.1.0 trimesh==5.2.4 cholespy==2.2.0"

if [ "${1:-}" = fetch ]; then
  target=${GPU_PYTHON_VERSION:-3.12}
  mkdir -p "$WHEELS"
  for spec in $NEEDED; do
    if ! "$PY" -m pip download -q --no-deps --only-binary=:all: --python-version "$target" \
        --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
        --platform manylinux2014_x86_64 -d "$WHEELS" "$spec" 2>/dev/null; then
      # pure-Python packages published as source only (antlr4): build the wheel here
      "$PY" -m pip wheel -q --no-deps -w "$WHEELS" "$spec" || exit 1
    fi
  done
  ls -l "$WHEELS"
  exit 0
fi

out=${1:-${OUT:-gpu_check}}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
if ! "$PY" -c "import hydra, omegaconf, potpourri3d, robust_laplacian, trimesh, cholespy" \
    2>/dev/null \
    && compgen -G "$WHEELS/*.whl" >/dev/null; then
  site=$(mktemp -d)
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$site" \
    "$WHEELS"/*.whl || exit 1
  export PYTHONPATH=$site${PYTHONPATH:+:$PYTHONPATH}
fi
export PYTHONPATH=$PWD/src${PYTHONPATH:+:$PYTHONPATH}

{
  nvidia-smi
  "$PY" -c "import torch; print('torch', torch.__version__, torch.cuda.get_device_name())"
  "$PY" -c "import rfmnet, hydra, potpourri3d; print('rfmnet imports')"
} >"$out/env.txt" 2>&1
cat "$out/env.txt"

echo "== 1. CUDA tests"
# `-m gpu tests`: the cuda case of every test that takes `device` (tests/conftest.py). Collecting
# imports every test module: those importing a dev-only package this Python lacks are left out,
# by name (none holds a gpu test; put gpu tests elsewhere).
log=$out/cuda_tests.log
: >"$log"
leave_out=()
for mod in hypothesis nbformat nbclient; do
  "$PY" -c "import $mod" 2>/dev/null && continue
  for f in $(grep -rlE "^(import|from) $mod( |\.|$)" --include='*.py' tests); do
    echo "leaving out $f (no $mod here)" | tee -a "$log"
    leave_out+=("--ignore=$f")
  done
done
timeout 240 "$PY" -m pytest -q -p no:cacheprovider -rs -m gpu ${leave_out[@]+"${leave_out[@]}"} \
  tests 2>&1 | tee -a "$log"
status=${PIPESTATUS[0]}

echo "== 2. bench on the GPU"
timeout 330 "$PY" benchmarks/bench.py --device cuda --sizes 5000 20000 --ops sinkhorn step \
  --rounds 2 --json "$out/gpu_bench.json" 2>&1 | tee "$out/gpu_bench.log"

if [ -d data/HUMANS ]; then
  echo "== 3. python train.py trainer=gpu (300 steps)"
  run_dir=$(mktemp -d)
  timeout 240 "$PY" train.py trainer=gpu data=humans trainer.max_steps=300 \
    trainer.val_check_interval=300 data.max_val_pairs=20 test_after_fit=false \
    hydra.run.dir="$run_dir" 2>&1 | tail -40 | tee "$out/train.log"
  metrics=$(find "$run_dir" -name metrics.csv | head -1)
  [ -n "$metrics" ] && cp "$metrics" "$out/train_metrics.csv"
fi
exit "$status"
