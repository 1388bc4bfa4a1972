#!/usr/bin/env bash
# Install aigtool and what it needs on a fresh Debian 12 machine (run as root).
#   scripts/setup.sh          runtime only
#   scripts/setup.sh test     runtime + test dependencies
#   scripts/setup.sh bench    runtime + test + benchmark peers (pyoctomap)
set -euo pipefail
cd "$(dirname "$0")/.."
extra="${1:-}"
# open3d's wheel links against libusb-1.0 (and libgomp); Debian ships neither by default.
need=()
for pkg in libusb-1.0-0 libgomp1; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ "${#need[@]}" -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
case "$extra" in
  "") spec="." ;;
  test) spec=".[test,survey]" ;;
  bench) spec=".[test,survey,bench]" ;;
  *) echo "usage: scripts/setup.sh [test|bench]" >&2; exit 2 ;;
esac
python3 -m pip install -q --disable-pip-version-check --root-user-action=ignore -e "$spec"
