#!/usr/bin/env bash
# The one-command check of a machine with an OpenCL GPU (docs/portability.md): lists the device,
# runs the kernel and detector test suites on it, parity with the golden files, the detector
# bench and the kernel microbenchmarks, all with the GPU tunables, and writes one summary
# (pass/fail per suite, per-stage ms, GFLOP/s per op) to a Markdown file. Without a GPU
# (Oclgrind's simulated one does not count) it says so and exits 1 having run nothing.
#
# usage: scripts/gpu-check.sh [--output FILE] [--build DIR] [--device SEL] [--allow-cpu] [--quick]
#   --output FILE  the summary (default BUILD/gpu-check/summary.md)
#   --build DIR    an existing build with the tests and benchmarks (default: build the release
#                  preset, as scripts/test.sh does)
#   --device SEL   the runtime's device selector (CN3D_DEVICE grammar; default gpu, or with
#                  --allow-cpu the runtime's usual choice)
#   --allow-cpu    accept a device that is no GPU: CI runs everything but the device choice
#                  on PoCL this way (the GPU tunables are forced there by CN3D_TUNABLES=gpu)
#   --quick        a smoke run: two suites, the tiny model's golden file and bench, and one
#                  short benchmark per microbenchmark program
# Exits 0 when every suite and parity check passed (timings are reported, not judged).
set -euo pipefail
cd "$(dirname "$0")/.."

output="" build="" device="" allow_cpu=0 quick=0
while (($#)); do
  case "$1" in
    --output) output=$2; shift 2 ;;
    --build) build=$2; shift 2 ;;
    --device) device=$2; shift 2 ;;
    --allow-cpu) allow_cpu=1; shift ;;
    --quick) quick=1; shift ;;
    -h | --help) sed -n '2,18p' "$0"; exit 0 ;;
    *) echo "unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done

# A GPU by default; with --allow-cpu the runtime's usual choice (CN3D_DEVICE, else its default).
if [[ -z "$device" ]]; then
  if ((allow_cpu)); then device=${CN3D_DEVICE:-}; else device=gpu; fi
fi

scripts/install-deps.sh
# Before anything is built or run: is there a GPU at all? clinfo lists every ICD's devices.
if ((!allow_cpu)) && ! clinfo 2> /dev/null | awk '
    /^ *Platform Name/ { platform = $0 }
    /^ *Device Type/ && /GPU/ && platform !~ /Oclgrind/ { found = 1 }
    END { exit !found }'; then
  echo "gpu-check: no OpenCL GPU on this machine (Oclgrind's simulated GPU does not count);" \
    "nothing was run. Devices found:" >&2
  clinfo -l 2> /dev/null | sed 's/^/  /' >&2 || echo "  (clinfo lists none)" >&2
  exit 1
fi

if [[ -z "$build" ]]; then
  build=build/release
  cmake --preset release > /dev/null
  cmake --build --preset release -j "$(nproc)"
fi
cli="$build/host/centernet3d"
output=${output:-$build/gpu-check/summary.md}
work="$build/gpu-check"
mkdir -p "$work" "$(dirname "$output")"
export CN3D_DEVICE=$device CN3D_TUNABLES=gpu POCL_CACHE_DIR=${POCL_CACHE_DIR:-$build/pocl-cache}

# The runtime's own choice, which every step below makes again from CN3D_DEVICE.
"$cli" devices > "$work/devices.txt"
selected=$(sed -n 's/^selected: //p' "$work/devices.txt")
if ((!allow_cpu)) && [[ "$selected" != *"(GPU,"* ]]; then
  echo "gpu-check: the runtime selects '$selected' for '$device', which is no GPU; nothing was run" >&2
  exit 1
fi
echo "gpu-check on $selected"

status=0
# 1. Test suites on the device, its own limits.
suites=()
((quick)) && suites=(--suites "device_limits_test kernel_build_test")
scripts/test-gpu-limits.sh --build "$build" --out "$work/suites" "${suites[@]}" native | tee "$work/suites.txt" ||
  status=1

# 2. Parity with the independent reference's golden files (python3 with numpy).
golden=(tests/data/reference/tiny-test-m7-s3.json)
((quick)) || golden+=(tests/data/reference/kitti-car-code-m11-s4.json tests/data/reference/kitti-car-small-shipped-s5.json)
python=""
for candidate in python3 /usr/bin/python3; do
  "$candidate" -c 'import numpy' 2> /dev/null && { python=$candidate; break; }
done
: > "$work/parity.txt"
for file in "${golden[@]}"; do
  if "$python" tests/check_reference_golden.py "$cli" "$file" > "$work/parity-$(basename "$file").log" 2>&1
  then echo "pass $(basename "$file")" >> "$work/parity.txt"
  else echo "FAIL $(basename "$file")" >> "$work/parity.txt"; status=1
  fi
done
cat "$work/parity.txt"

# 3. The detector bench: the spec-size random model (and the shipped trained one) on a KITTI
# frame where ../shared has one, else on the built-in scene.
frame=${CN3D_SHARED_DIR:-../shared}/data/kitti/training/velodyne_reduced/000000.bin
points=()
[[ -f "$frame" ]] && points=(--points "$frame")
frames=(--frames 20 --warmup 3)
configs=(models/kitti-car-code.json)
if ((quick)); then
  frames=(--frames 1 --warmup 0)
  configs=(models/tiny-test.json)
  points=()
fi
: > "$work/detector-bench.txt"
for config in "${configs[@]}"; do
  model="$work/$(basename "$config" .json).safetensors"
  "$cli" random-model --config "$config" --seed 0 --output "$model" > /dev/null
  { echo "## $(basename "$config" .json) (random weights, seed 0)"
    "$cli" bench --model "$model" "${points[@]}" "${frames[@]}"; } >> "$work/detector-bench.txt"
done
if ((!quick)); then
  { echo "## kitti-car-small (the shipped trained model)"
    "$cli" bench --model models/kitti-car-small.safetensors "${points[@]}" "${frames[@]}"; } \
    >> "$work/detector-bench.txt"
fi

# 4. Kernel microbenchmarks at the KITTI shapes, the tunables the device gets by default.
declare -A filters=(
  [conv2d_bench]='default|conv_transpose|head_'
  [deform_conv2d_bench]='/default'
  [kswarp_peaks_bench]='.'
  [sparse_encoder_bench]='.'
  [voxelize_bench]='.'
)
if ((quick)); then
  filters=(
    [conv2d_bench]='^offset_conv3x3_bias/default'
    [deform_conv2d_bench]='^dcnv2_128to16x200x176/default'
    [kswarp_peaks_bench]='/C1/scene'
    [voxelize_bench]='^voxelize_device'
  )
fi
for bench in "${!filters[@]}"; do
  "$build/bench/$bench" --benchmark_filter="${filters[$bench]}" \
    --benchmark_out="$work/$bench.json" --benchmark_out_format=json > "$work/$bench.log" 2>&1 ||
    { echo "FAIL $bench: $work/$bench.log" >&2; status=1; }
done

"${python:-python3}" - "$output" "$work" "$selected" "$status" << 'EOF'
import glob, json, os, subprocess, sys, time

output, work, device, status = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
lines = [f"# GPU check: {device}", ""]
commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
lines += [f"- date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, commit "
          f"{commit.stdout.strip() or '?'}, load average {os.getloadavg()[0]:.2f}",
          f"- result: {'PASS' if status == 0 else 'FAIL'} (suites and parity)", ""]
lines += ["## Device", "", "```"] + open(f"{work}/devices.txt").read().rstrip().split("\n") + ["```", ""]

def results(path, title):
    rows = [line.split(" ", 1) for line in open(path) if line.startswith(("pass ", "FAIL "))]
    out = [f"## {title}", "", "| | result |", "|---|---|"]
    return out + [f"| {name.strip()} | {verdict} |" for verdict, name in rows] + [""]

lines += results(f"{work}/suites.txt", "Test suites (CN3D_TUNABLES=gpu, the device's own limits)")
lines += results(f"{work}/parity.txt", "Parity with the golden files (tests/check_reference_golden.py)")
lines += ["## Detector bench (`centernet3d bench`, per-stage ms)", "", "```"]
lines += open(f"{work}/detector-bench.txt").read().rstrip().split("\n") + ["```", ""]
lines += ["## Kernel microbenchmarks", "", "| benchmark | ms | GFLOP/s |", "|---|---|---|"]
for path in sorted(glob.glob(f"{work}/*_bench.json")):
    text = open(path).read()
    if not text.strip():  # the program failed or its filter matched nothing: see its .log
        lines.append(f"| {os.path.basename(path)[:-5]}: no result, see {path[:-5]}.log | | |")
        continue
    for run in json.loads(text).get("benchmarks", []):
        scale = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[run.get("time_unit", "ns")]
        ms = run.get("kernel_ms", run.get("ms", run["real_time"] * scale))
        gflops = run.get("GFLOPs")
        lines.append(f"| {run['name']} | {ms:.3f} | {'' if gflops is None else f'{gflops:.1f}'} |")
open(output, "w").write("\n".join(lines) + "\n")
print(f"summary: {output}")
EOF
exit $status
