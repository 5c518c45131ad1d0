#!/usr/bin/env bash
# `centernet3d random-model` and `model-info` from the command line: the same seed gives the same
# bytes, another seed other bytes, the file loads, and bad input is one line on stderr with a
# non-zero exit. usage: cli_random_model_test.sh CENTERNET3D_BINARY (from the repository root)
set -euo pipefail
bin=$1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$bin" random-model --config models/tiny-test.json --seed 7 --output "$tmp/a.safetensors"
"$bin" random-model --config models/tiny-test.json --seed 7 --output "$tmp/b.safetensors"
"$bin" random-model --config models/tiny-test.json --seed 8 --output "$tmp/c.safetensors"
cmp "$tmp/a.safetensors" "$tmp/b.safetensors"
if cmp -s "$tmp/a.safetensors" "$tmp/c.safetensors"; then echo "FAIL: seeds 7 and 8 agree"; exit 1; fi
"$bin" model-info --model "$tmp/a.safetensors" | grep -q "147 tensors"

expect_error() {  # expect_error FRAGMENT COMMAND...
  local fragment=$1
  shift
  if "$@" >"$tmp/out" 2>"$tmp/err"; then echo "FAIL: succeeded: $*"; exit 1; fi
  [[ $(wc -l <"$tmp/err") -eq 1 ]] || { echo "FAIL: not one line:"; cat "$tmp/err"; exit 1; }
  grep -qF -- "$fragment" "$tmp/err" || { echo "FAIL: expected '$fragment':"; cat "$tmp/err"; exit 1; }
}
expect_error "no such config file" "$bin" random-model --config "$tmp/none.json" --output "$tmp/x"
printf '{"version": 1' >"$tmp/bad.json"
expect_error "invalid JSON" "$bin" random-model --config "$tmp/bad.json" --output "$tmp/x"
sed 's/"top_k": 50/"top_k": 0/' models/tiny-test.json >"$tmp/topk.json"
expect_error "decode.top_k must be in" "$bin" random-model --config "$tmp/topk.json" --output "$tmp/x"
expect_error "--output" "$bin" random-model --config models/tiny-test.json
expect_error "cannot open for writing" "$bin" random-model --config models/tiny-test.json \
  --output "$tmp/no/such/dir/m.safetensors"
expect_error "no such file" "$bin" model-info --model "$tmp/none.safetensors"
head -c 100 "$tmp/a.safetensors" >"$tmp/cut.safetensors"
expect_error "truncated" "$bin" model-info --model "$tmp/cut.safetensors"
echo "random-model CLI test passed"
