#!/usr/bin/env bash
# Installing Oclgrind changes no default device (docs/oclgrind.md): Debian's package registers
# no ICD, and the default never selects the simulator while another device exists. With
# Oclgrind's ICD registered beside PoCL (listed first) the default and `cpu` still pick PoCL and
# only a name selects the simulator; under the `oclgrind` wrapper it is the only device and the
# default. usage: cli_device_default_test.sh CENTERNET3D_BINARY
set -euo pipefail
bin=$1
unset CN3D_DEVICE
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

selected() { "$@" | sed -n 's/^selected: //p'; }
expect() {  # expect WHAT PATTERN COMMAND...: the selected device matches PATTERN
  local what=$1 pattern=$2 got
  shift 2
  got=$(selected "$@")
  [[ "$got" == *"$pattern"* ]] || { echo "FAIL: $what selected '$got', expected *$pattern*"; exit 1; }
  echo "ok: $what -> $got"
}

# The machine's own ICDs: whatever is installed (a GPU's driver wins where there is one), never
# the simulator.
got=$(selected "$bin" devices)
[[ -n "$got" && "$got" != *Oclgrind* ]] || { echo "FAIL: default selected '$got'"; exit 1; }
echo "ok: default -> $got"

pocl=/etc/OpenCL/vendors/pocl.icd
[[ -f $pocl ]] || { echo "skip: PoCL's ICD is not installed ($pocl)"; exit 77; }
icd=/usr/lib/oclgrind/liboclgrind-rt-icd.so
if [[ ! -f $icd ]] || ! command -v oclgrind >/dev/null; then
  echo "skip: Oclgrind is not installed (scripts/install-deps.sh installs it)"
  exit 77
fi
mkdir "$tmp/vendors"
echo "$icd" >"$tmp/vendors/0-oclgrind.icd"
cp "$pocl" "$tmp/vendors/1-pocl.icd"
registered=(env OCL_ICD_VENDORS="$tmp/vendors" "$bin" devices)
"${registered[@]}" | grep -q "Oclgrind" || { echo "FAIL: the test ICD did not load Oclgrind"; exit 1; }
expect "default, Oclgrind registered" "Portable Computing Language" "${registered[@]}"
expect "cpu, Oclgrind registered" "Portable Computing Language" "${registered[@]}" --device cpu
expect "by name, Oclgrind registered" "Oclgrind" "${registered[@]}" --device oclgrind
expect "under the oclgrind wrapper" "Oclgrind" oclgrind "$bin" devices
