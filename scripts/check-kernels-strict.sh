#!/usr/bin/env bash
# Compiles every kernels/*.cl file with clang 15 as strict OpenCL C 1.2 for SPIR (32-bit `spir`
# and 64-bit `spir64`: no PoCL-only behaviour, only the extensions OpenCL 1.2 makes core,
# warnings as errors), translates each to SPIR-V 1.0 with llvm-spirv-15 and validates it with
# spirv-val for the OpenCL 1.2 environment (docs/portability.md).
#
# Each file is compiled with its own defaults (the #ifndef tunables at its top) and with every
# option set the runtime passes: with --cli, this script records them itself (for every model
# config in models/, with the CPU and with the GPU tunables, through CN3D_KERNEL_BUILD_LOG:
# `detect` builds the whole Detector, every kernel of the model, then refuses the 1-byte point
# file, so no frame runs); more logs (e.g. one written while test suites ran) can be given.
#
# usage: scripts/check-kernels-strict.sh [--cli build/release/host/centernet3d] [BUILD_LOG...]
set -euo pipefail
cd "$(dirname "$0")/.."

cli=""
logs=()
while (($#)); do
  case "$1" in
    --cli) cli="$2"; shift 2 ;;
    -h | --help) sed -n '2,13p' "$0"; exit 0 ;;
    *) logs+=("$1"); shift ;;
  esac
done

scripts/install-deps.sh
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

if [[ -n "$cli" ]]; then
  printf 'x' > "$work/point.bin"
  for config in models/*.json; do
    grep -q '"network"' "$config" || continue  # accuracy records are no model configs
    name=$(basename "$config" .json)
    model="$work/$name.safetensors"
    "$cli" random-model --config "$config" --seed 0 --output "$model" > /dev/null
    for tunables in cpu gpu; do
      # The refusal of the 1-byte frame is expected; a failed model build is not.
      if CN3D_TUNABLES=$tunables CN3D_KERNEL_BUILD_LOG="$work/recorded.log" \
        "$cli" detect --model "$model" --points "$work/point.bin" > /dev/null 2> "$work/err"; then
        echo "unexpected: detect accepted a 1-byte point file" >&2; exit 1
      fi
      if ! grep -q "point.bin" "$work/err"; then
        echo "recording $name ($tunables tunables) failed:" >&2; cat "$work/err" >&2; exit 1
      fi
    done
  done
  logs+=("$work/recorded.log")
fi

# Warnings not enforced, and why:
#  declaration-after-statement  C99, on which OpenCL C is based, allows it
#  sign-conversion   the kernels index in int (the same 32 bits on every device) and vloadn /
#                    vstoren take size_t; every index is non-negative by construction
#  float-equal       the max-pool peak test compares a value with the maximum of a set that
#                    holds it: exact by construction
#  cast-align        float* kernel arguments cast to float8*: buffer bases are aligned to
#                    CL_DEVICE_MEM_BASE_ADDR_ALIGN, at least the largest built-in type
#  unused-macros     tunables with defaults that some variants of a file do not read
#  unused-parameter  helpers keep one signature across the compile-time forms (KSWarp off /
#                    code / paper); a form that ignores an input leaves its parameter unused
warnings=(-Werror -Weverything -Wno-declaration-after-statement -Wno-sign-conversion
  -Wno-float-equal -Wno-cast-align -Wno-unused-macros -Wno-unused-parameter)
# OpenCL 1.2's core features only: no extension beyond what every 1.2 device has.
core="-all,+cl_khr_byte_addressable_store,+cl_khr_global_int32_base_atomics"
core+=",+cl_khr_global_int32_extended_atomics,+cl_khr_local_int32_base_atomics"
core+=",+cl_khr_local_int32_extended_atomics"

# One job per line: file, then the options (the runtime's, starting with -cl-std=CL1.2).
for file in kernels/*.cl; do printf '%s\t%s\n' "$(basename "$file")" "-cl-std=CL1.2"; done \
  > "$work/jobs"
for log in ${logs[@]+"${logs[@]}"}; do
  if [[ -f "$log" ]]; then cat "$log" >> "$work/jobs"; else echo "note: no build log $log" >&2; fi
done
sort -u "$work/jobs" -o "$work/jobs"

failures=0
count=0
while IFS=$'\t' read -r file options; do
  read -r -a option_words <<< "$options"
  for target in spir spir64; do
    count=$((count + 1))
    out="$work/$count"
    # SPIR-V from unoptimized IR: llvm-spirv 15 emits invalid structured loop merges for some
    # optimized loops (a translator limitation); drivers optimize SPIR-V themselves.
    if ! clang-15 -x cl -target "$target" -Xclang -finclude-default-header -Xclang -cl-ext="$core" \
      -I kernels "${warnings[@]}" "${option_words[@]}" -O0 -c -emit-llvm -o "$out.bc" \
      "kernels/$file" 2> "$out.log" ||
      ! llvm-spirv-15 --spirv-max-version=1.0 --spirv-ext=-all "$out.bc" -o "$out.spv" \
        2>> "$out.log" ||
      ! spirv-val --target-env opencl1.2 "$out.spv" >> "$out.log" 2>&1; then
      echo "FAIL $file ($target) $options" >&2
      sed 's/^/    /' "$out.log" >&2
      failures=$((failures + 1))
    fi
  done
done < "$work/jobs"

jobs=$(wc -l < "$work/jobs")
if ((failures)); then
  echo "strict kernel check: $failures of $count compiles failed" >&2
  exit 1
fi
echo "strict kernel check: $jobs option sets x {spir, spir64}: $count compiles, SPIR-V valid"
