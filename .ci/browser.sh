#!/usr/bin/env bash
# CI's browser step (make test-browser): the report opened in headless Chromium. Debian's chromium
# ($CHROMIUM, else chromium or chromium-browser on PATH; apt-get installs it when root and missing),
# then the browser tests (tests/benchmarks/test_report_in_browser.py, marker browser):
# benchmarks/report_in_browser.py on a tiny report with a planted broken image (must fail, naming it)
# and on a good one (must pass). Where chromium cannot be had it says why: SKIPPED and exit 0, or
# under CI a failure (.ci/skip.sh).
set -uo pipefail
cd "$(dirname "$0")/.."
. .ci/skip.sh
BIN=${BIN:-.venv/bin}
skip() { ci_skip browser "$@"; }

CHROMIUM=${CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}
if [ -z "$CHROMIUM" ]; then
  command -v apt-get >/dev/null || skip "no chromium on PATH and no apt-get on this machine (Debian's chromium package is needed)"
  [ "$(id -u)" -eq 0 ] || skip "no chromium on PATH; installing it needs root (apt-get install chromium)"
  apt-get update -qq >/dev/null 2>&1 || skip "apt-get update failed (no network?)"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null 2>&1 || skip "apt-get install chromium failed"
  CHROMIUM=$(command -v chromium) || skip "apt-get installed chromium, but no chromium is on PATH"
fi
export CHROMIUM
set -e
echo "Chromium: $CHROMIUM"
"$BIN/python" -m pytest -q -m browser tests/benchmarks/test_report_in_browser.py
