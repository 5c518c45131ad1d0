#!/usr/bin/env bash
# The host code under AddressSanitizer + UndefinedBehaviorSanitizer (preset `asan`): the
# parsers, model loading, evaluation, voxelization, the synthetic scenes, the runtime layer, the
# BEV renderer and the Detector's error paths (detector_limits_test: injected device failures, refusals,
# 10 million points). The other suites that spend their time in PoCL's JIT-compiled kernels are left to scripts/test.sh
# (the kernels are not instrumented, and under ASan they only run slower). Leaks inside PoCL
# and LLVM are suppressed (tests/sanitizers/lsan.supp); any other finding fails the run.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
suites=(point_cloud_test kitti_label_test feature_map_test bev_image_test runtime_test
        voxelize_test model_safetensors_test model_config_test model_file_test
        eval_iou_test eval_ap_test eval_crosscheck_test synthetic_scene_test
        detector_limits_test)
cmake --preset asan >/dev/null
cmake --build --preset asan -j "$(nproc)" --target "${suites[@]}"
export POCL_CACHE_DIR="$PWD/build/asan/pocl-cache"
# intercept_tls_get_addr=0: the sanitizer runtime of GCC up to 13 (Debian 12 has 12) mistakes a
# malloc'd dynamic-TLS block that happens to sit at offset 16 of a page for a pre-2.25 glibc
# header, and LeakSanitizer's tracer then segfaults at exit ("Tracer caught signal 11"): a
# rare CI failure that reports no leak (PoCL and LLVM use dynamic TLS). Mudlet/Mudlet#9930.
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:intercept_tls_get_addr=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
export LSAN_OPTIONS="suppressions=$PWD/tests/sanitizers/lsan.supp"
passed=0 failed=0
for suite in "${suites[@]}"; do
  if "build/asan/tests/$suite" --gtest_brief=1 >"build/asan/$suite.log" 2>&1; then
    passed=$((passed + 1))
  else
    failed=$((failed + 1))
    echo "== $suite failed under the sanitizers:"
    tail -n 60 "build/asan/$suite.log"
  fi
done
echo "sanitizers: $passed passed, $failed failed"
[[ $failed -eq 0 ]]
