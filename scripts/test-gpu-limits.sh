#!/usr/bin/env bash
# Runs the test suites that launch kernels (every op against its plain C++ reference, the
# sparse encoder, the whole Detector) with the GPU tunables and the limits of real GPUs imposed
# on the test device (docs/portability.md):
#   desktop  CN3D_LIMIT_MAX_WORK_GROUP=256, CN3D_LIMIT_LOCAL_MEM=32768
#   mobile   CN3D_LIMIT_MAX_WORK_GROUP=64,  CN3D_LIMIT_LOCAL_MEM=16384, CN3D_LIMIT_ADDRESS_BITS=32
#   narrow   CN3D_LIMIT_MAX_WORK_GROUP=16 (below every op's preferred GPU local size, so each
#            launch is fitted: the results must not change)
#   native   the device's own limits (scripts/gpu-check.sh, on a real GPU)
# Default: desktop, mobile, narrow. Logs go to OUT (default BUILD/gpu-limits), and every
# program built is recorded in OUT/kernel-builds.log, which scripts/check-kernels-strict.sh
# compiles strictly. Prints "pass|FAIL SUITE (N s)" per suite; exits 1 if any suite fails.
#
# usage: scripts/test-gpu-limits.sh [--build DIR (build/release)] [--out DIR] [--suites "A B"]
#                                   [PROFILE...]
set -euo pipefail
cd "$(dirname "$0")/.."

build=build/release
out=""
suites=(device_limits_test kernel_build_test voxelize_test sparse_conv_test sparse_encoder_test
  conv2d_test conv_transpose2d_test deform_conv2d_test head_test kswarp_peaks_test
  detector_test detector_limits_test)
profiles=()
while (($#)); do
  case "$1" in
    --build) build=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --suites) read -r -a suites <<< "$2"; shift 2 ;;
    *) profiles+=("$1"); shift ;;
  esac
done
((${#profiles[@]})) || profiles=(desktop mobile narrow)

out=${out:-$build/gpu-limits}
mkdir -p "$out"
: > "$out/kernel-builds.log"
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-$build/pocl-cache}
export CN3D_TUNABLES=gpu CN3D_KERNEL_BUILD_LOG="$out/kernel-builds.log"

failed=()
for profile in "${profiles[@]}"; do
  case "$profile" in
    desktop) limits=(CN3D_LIMIT_MAX_WORK_GROUP=256 CN3D_LIMIT_LOCAL_MEM=32768) ;;
    mobile) limits=(CN3D_LIMIT_MAX_WORK_GROUP=64 CN3D_LIMIT_LOCAL_MEM=16384
      CN3D_LIMIT_ADDRESS_BITS=32) ;;
    narrow) limits=(CN3D_LIMIT_MAX_WORK_GROUP=16) ;;
    native) limits=() ;;
    *) echo "unknown profile '$profile' (desktop, mobile, narrow, native)" >&2; exit 2 ;;
  esac
  echo "== $profile: ${limits[*]} CN3D_TUNABLES=gpu"
  for suite in "${suites[@]}"; do
    binary="$build/tests/$suite"
    [[ -x "$binary" ]] || { echo "missing $binary (build the tests first)" >&2; exit 2; }
    log="$out/$profile-$suite.log"
    start=$SECONDS
    if env ${limits[@]+"${limits[@]}"} "$binary" --gtest_brief=1 > "$log" 2>&1; then
      echo "pass $suite ($((SECONDS - start)) s)"
    else
      echo "FAIL $suite ($((SECONDS - start)) s): $log"
      grep -E '^\[  FAILED  \]|Failure|what\(\)' "$log" | head -20 | sed 's/^/        /'
      failed+=("$profile/$suite")
    fi
  done
done

if ((${#failed[@]})); then
  echo "GPU-limit runs failed: ${failed[*]}" >&2
  exit 1
fi
echo "GPU-limit runs: ${#profiles[@]} profiles x ${#suites[@]} suites passed"
