#!/usr/bin/env bash
# Installs the Debian packages the project builds and tests with, if any is missing, or the
# packages named as arguments instead (tools/train/setup.sh). As root it runs apt-get;
# otherwise it prints the exact command and fails. Everything it prints goes to stderr, so
# `scripts/run.sh > result.json` holds only the result even on a fresh machine.
set -euo pipefail

packages=(
  build-essential cmake
  ocl-icd-opencl-dev opencl-c-headers opencl-clhpp-headers pocl-opencl-icd clinfo
  oclgrind  # scripts/test-oclgrind.sh; registers no ICD, so PoCL stays the default (docs/oclgrind.md)
  libeigen3-dev nlohmann-json3-dev libpng-dev
  libgtest-dev libbenchmark-dev
  clang-15 libclang-common-15-dev llvm-spirv-15 spirv-tools
  python3-numpy
  pybind11-dev python3-dev python3-venv python3-pytest
)
(($#)) && packages=("$@")

missing=()
for package in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$package" 2>/dev/null || true)
  [[ "$status" == "install ok installed" ]] || missing+=("$package")
done
[[ ${#missing[@]} -eq 0 ]] && exit 0

command="apt-get update && apt-get install -y --no-install-recommends ${missing[*]}"
if [[ $(id -u) -ne 0 ]]; then
  echo "missing packages: ${missing[*]}" >&2
  echo "run as root: $command" >&2
  exit 1
fi
echo "installing: ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >&2
apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
