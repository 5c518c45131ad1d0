#!/usr/bin/env bash
# The installed C++ package (api/, docs/install.md) as another project sees it: `cmake --install`
# of this build into a fresh prefix, examples/consumer configured and built against it with
# find_package(centernet3d), and one detection through it that must find the CLI's boxes.
# Also checks that the installed headers are the public one alone (no OpenCL, no internals), that
# the library exports its API alone, and that the consumer does not link OpenCL itself.
# usage: consumer_test.sh BUILD_DIR CLI
set -euo pipefail
build=$(realpath "$1") cli=$2
work=$build/consumer-test
rm -rf "$work"
prefix=$work/prefix
cmake --install "$build" --prefix "$prefix" >"$work.install.log" 2>&1 ||
  { cat "$work.install.log"; exit 1; }

headers=$(cd "$prefix/include" && find . -type f | sort)
[[ $headers == "./centernet3d/centernet3d.h" ]] ||
  { echo "installed headers should be centernet3d/centernet3d.h alone, are: $headers"; exit 1; }
if grep -nE '#include *[<"](CL/|host/|runtime/|Eigen|nlohmann)' "$prefix/include/centernet3d/centernet3d.h"; then
  echo "the public header includes OpenCL or internal headers"; exit 1
fi
[[ -f $prefix/lib/cmake/centernet3d/centernet3d-config.cmake ]] || { echo "no package config"; exit 1; }
# The library exports its API and nothing else (no OpenCL wrapper, Eigen or runtime symbols).
foreign=$(nm -D --defined-only -C "$prefix/lib/libcenternet3d.so" | awk '{$1 = $2 = ""; print}' |
          grep -v '^ *centernet3d::' || true)
[[ -z $foreign ]] || { echo "libcenternet3d.so exports more than its API:"; echo "$foreign"; exit 1; }

cmake -S examples/consumer -B "$work/build" -DCMAKE_BUILD_TYPE=Release \
      -DCMAKE_PREFIX_PATH="$prefix" >"$work.configure.log" 2>&1 || { cat "$work.configure.log"; exit 1; }
cmake --build "$work/build" >"$work.build.log" 2>&1 || { cat "$work.build.log"; exit 1; }
exe=$work/build/detect_one
if readelf -d "$exe" | grep -q 'NEEDED.*libOpenCL'; then
  echo "detect_one links libOpenCL itself: OpenCL leaked into the package's interface"; exit 1
fi

model=models/kitti-car-small.safetensors
"$cli" synth --seed 4 --output "$work/scene.bin" >/dev/null
"$exe" "$model" "$work/scene.bin" >"$work/out.txt" || { cat "$work/out.txt"; exit 1; }
cat "$work/out.txt"
# The same boxes as the CLI: class, score and box, each float printed with 9 digits.
"$cli" detect --model "$model" --points "$work/scene.bin" 2>/dev/null |
  /usr/bin/python3 -c '
import json, sys
for b in json.load(sys.stdin)["boxes"]:
    print(b["class"], *("%.9g" % b[k] for k in ("score", "x", "y", "z", "l", "w", "h", "yaw")))
' >"$work/cli-boxes.txt"
[[ -s $work/cli-boxes.txt ]] || { echo "the CLI found no box on the scene: nothing compared"; exit 1; }
diff <(grep -E '^[A-Za-z]+ -?[0-9]' "$work/out.txt" | grep -v ': ') "$work/cli-boxes.txt" ||
  { echo "detect_one's boxes differ from the CLI's"; exit 1; }
echo "consumer: installed package found, built and ran; $(wc -l <"$work/cli-boxes.txt") boxes equal to the CLI's"
