#!/usr/bin/env bash
# Builds the libFuzzer targets (preset `fuzz`: clang 15, ASan + UBSan) and runs each for a
# bounded time over a copy of its seed corpus (tests/fuzz/corpus/<target>, never written to).
# Usage: scripts/fuzz.sh [seconds-per-target] (default 45). Any crash, uncaught exception,
# sanitizer report, leak, timeout (10 s per input) or RSS over 2 GiB fails the run; the input
# is kept under build/fuzz/run/<target>/ and its reproduction command printed.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=${1:-45}
scripts/install-deps.sh
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz -j "$(nproc)"

# Largest input per target: a few KB of text or points; model files need room for a tiny model
# (the seeds are 17 KB) and its mutations.
declare -A max_len=([point_cloud]=4097 [calib]=4096 [label]=4096 [model_config]=8192
                    [model_file]=65536)
targets=(point_cloud calib label model_config model_file)
run=build/fuzz/run
rm -rf "$run"
export ASAN_OPTIONS="detect_leaks=1:allocator_may_return_null=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
failed=0
for target in "${targets[@]}"; do
  dir="$run/$target"
  mkdir -p "$dir/crashes"
  cp -r "tests/fuzz/corpus/$target" "$dir/corpus"
  dict=()
  [[ -f "tests/fuzz/$target.dict" ]] && dict=("-dict=tests/fuzz/$target.dict")
  binary="build/fuzz/tests/fuzz/${target}_fuzz"
  if "$binary" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
      -max_len="${max_len[$target]}" -print_final_stats=1 -artifact_prefix="$dir/crashes/" \
      "${dict[@]}" "$dir/corpus" >"$dir/log" 2>&1; then
    result=ok
  else
    result=FAILED
    failed=$((failed + 1))
  fi
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$dir/log" | tail -n 1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$dir/log" | tail -n 1)
  cov=$(grep -oE 'cov: [0-9]+ ft: [0-9]+ corp: [0-9]+' "$dir/log" | tail -n 1 || true)
  printf 'fuzz %-12s %-6s %s runs in %s s (%s/s), %s\n' "$target" "$result" "${runs:-?}" \
    "$seconds" "${rate:-?}" "${cov:-no coverage line}"
  if [[ $result != ok ]]; then
    grep -E 'ERROR|SUMMARY|invariant|terminate|uncaught|Test unit written' "$dir/log" | head -n 20
    echo "   reproduce: $binary $dir/crashes/<file>   (full log: $dir/log)"
  fi
done
echo "fuzz: ${#targets[@]} targets, $failed failed"
[[ $failed -eq 0 ]]
