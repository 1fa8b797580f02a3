#!/usr/bin/env bash
# CI's TORCS step (make test-torcs): Debian's torcs 1.3.7 from apt, its source package for the
# headers, our robot built into a local TORCS dir, zcourse exported, and the TORCS tests (one of
# them drives the lane keeper to the end of the course in TORCS). Where apt, the torcs package or
# its source package cannot be had, it says why and exits 0 with a SKIPPED line.
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
# outside the checkout: TORCS's sources and binaries built from them never land in the repository
WORK=${TORCS_CI_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/comfort-irl/torcs-ci}
skip() { echo "SKIPPED: TORCS step: $*"; exit 0; }

if [ ! -x /usr/lib/x86_64-linux-gnu/torcs/torcs-bin ]; then
  command -v apt-get >/dev/null || skip "no apt-get on this machine (Debian's torcs package is needed)"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo -n"
  $SUDO apt-get update -qq >/dev/null 2>&1 || skip "apt-get update failed (no network or no root)"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq torcs g++ libplib-dev >/dev/null 2>&1 \
    || skip "apt-get install torcs g++ libplib-dev failed"
fi
mkdir -p "$WORK/src"
if [ -z "${TORCS_SRC:-}" ]; then
  TORCS_SRC=$(ls -d "$WORK"/src/torcs-1.3.7*/ 2>/dev/null | head -1)
  if [ -z "$TORCS_SRC" ]; then
    (cd "$WORK/src" && apt-get source -qq torcs >/dev/null 2>&1) \
      || skip "apt-get source torcs failed (the apt sources need deb-src lines for TORCS's headers)"
    TORCS_SRC=$(ls -d "$WORK"/src/torcs-1.3.7*/ | head -1)
  fi
fi
export TORCS_SRC
set -e
echo "TORCS source: $TORCS_SRC"
$BIN/comfort-irl torcs build --dir "$WORK/local" --torcs-src "$TORCS_SRC"
$BIN/comfort-irl torcs export-track zcourse --dir "$WORK/local"
$BIN/python -m pytest -q -m torcs tests/torcs
