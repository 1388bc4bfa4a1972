#!/usr/bin/env bash
# Install aigtool and what it needs on a fresh Debian 12 machine (run as root).
#   scripts/setup.sh          runtime only
#   scripts/setup.sh test     runtime + test dependencies
#   scripts/setup.sh bench    runtime + test + benchmark peers (pyoctomap)
# Everything goes into the virtual environment .venv/ of the checkout: Debian's own python3 is
# "externally managed" (PEP 668) and refuses pip installs into it. The environment sees the
# interpreter's site-packages (--system-site-packages), so packages already installed there are
# reused instead of downloaded again. Run the tool as .venv/bin/aigtool, the tests as
# .venv/bin/python -m pytest. PYTHON=/path/to/python3 picks the interpreter (default: python3).
set -euo pipefail
cd "$(dirname "$0")/.."
extra="${1:-}"
case "$extra" in
  "") spec="." ;;
  test) spec=".[test,survey,batch]" ;;
  bench) spec=".[test,survey,batch,bench]" ;;
  *) echo "usage: scripts/setup.sh [test|bench]" >&2; exit 2 ;;
esac
py="${PYTHON:-python3}"
# open3d's wheel links against libusb-1.0 (and libgomp); Debian ships neither by default.
# python3-venv brings ensurepip, without which Debian's python3 cannot make a venv.
need=()
for pkg in libusb-1.0-0 libgomp1; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
# Headless Chromium renders the HTML report in its test (tests/export/test_html_report.py).
if [ -n "$extra" ] && ! command -v chromium >/dev/null 2>&1 && ! dpkg -s chromium >/dev/null 2>&1
then
  need+=(chromium)
fi
if [ ! -x .venv/bin/python ] && ! "$py" -c "import ensurepip, venv" >/dev/null 2>&1; then
  need+=(python3-venv)
fi
if [ "${#need[@]}" -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
if [ ! -x .venv/bin/python ]; then
  "$py" -m venv --system-site-packages .venv
fi
.venv/bin/python -m pip install -q --disable-pip-version-check --root-user-action=ignore -e "$spec"
