#!/usr/bin/env bash
# CUDA tests and GPU benchmarks in one go, for the GPU machine (see README "GPU").
# Usage: bench/run_gpu.sh OUTDIR [quick]
# TEST_DEVICES=cuda runs the kernel tests on the GPU only (the parity tests still compare
# with the CPU): about half the device time of the default, all (CPU and GPU).
# Needs warp-lang importable (PYTHONPATH) and a CUDA device. Writes logs, pytest-benchmark
# JSON and the updated bench/RESULTS.md sections into OUTDIR.
set -uo pipefail
out=${1:?usage: bench/run_gpu.sh OUTDIR}
mode=${2:-full}
mkdir -p "$out"
export PYTHONUNBUFFERED=1 WARP_CACHE_PATH=${WARP_CACHE_PATH:-/tmp/exanav-warp-cache}
nvidia-smi -L | tee "$out/device.txt"
python3 -c "import warp as wp; wp.init(); print('warp', wp.__version__, [d.alias for d in wp.get_cuda_devices()])" | tee -a "$out/device.txt"
# The profiles first: they are short, and a run cut off by the time limit keeps them.
python3 bench/profile_follower.py --device cuda:0 --frames 200 2>&1 | tee "$out/profile.log"
python3 bench/profile_horizon.py --device cuda:0 2>&1 | tee "$out/horizon.log"
# Kernel tests on CPU and CUDA, or CUDA only with TEST_DEVICES=cuda (parity tests compare the two).
kernel_tests=$(ls tests/test_color.py tests/test_filters.py tests/test_horizon.py tests/test_stats.py \
  tests/test_quickshift.py tests/test_hamming.py tests/test_render.py tests/test_path_follower.py \
  tests/test_path_units.py tests/test_path_classify.py tests/test_device.py \
  tests/test_online_classifier.py 2>/dev/null)
# Without the contrib OpenCV (cv2.ximgproc) the graph segmenter cannot run: leave its
# cases out, and say so in the log, rather than count them as failures.
select=()
if ! python3 -c "import cv2; cv2.ximgproc" 2>/dev/null; then
  echo "cv2.ximgproc missing: graph-segmenter cases deselected" | tee "$out/cuda_tests.log"
  select=(-k "not graph and not opencv")
fi
python3 -m pytest -q -p no:cacheprovider --device "${TEST_DEVICES:-all}" "${select[@]}" $kernel_tests 2>&1 \
  | tee -a "$out/cuda_tests.log" | tail -25
[ "$mode" = quick ] && exit 0
# The photo-cycling benchmark reads $EXANAV_PHOTOS (copy the paths-dev images into the tree:
# the GPU machine has no shared/ folder).
benches="bench/test_bench_follow_photos.py bench/test_bench_follow.py bench/test_bench_quickshift.py \
  bench/test_bench_kernels.py"
[ -f bench/test_bench_render.py ] && benches="$benches bench/test_bench_render.py"
python3 -m pytest -q -p no:cacheprovider --device cuda $benches \
  --benchmark-json="$out/bench_cuda.json" --benchmark-columns=min,median,mean,rounds \
  2>&1 | tee "$out/bench_cuda.log" | tail -60
cp bench/RESULTS.md "$out/RESULTS.md"
