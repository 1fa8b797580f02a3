#!/usr/bin/env bash
# CI's TORCS step (make test-torcs): Debian's torcs 1.3.7 from apt, its source package for the
# headers, our robot built into a local TORCS dir, zcourse exported, and the TORCS tests (one of
# them drives the lane keeper to the end of the course in TORCS). Where the apt sources have no
# deb-src lines and it runs as root, it adds them in a sources file of its own (derived from the
# machine's deb entries). Where apt, the torcs package or its source package cannot be had, it
# says why: SKIPPED and exit 0, or under CI a failure (.ci/skip.sh).
set -uo pipefail
cd "$(dirname "$0")/.."
. .ci/skip.sh
BIN=${BIN:-.venv/bin}
# outside the checkout: TORCS's sources and binaries built from them never land in the repository
WORK=${TORCS_CI_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/comfort-irl/torcs-ci}
skip() { ci_skip torcs "$@"; }
# Our own sources files: the deb-src twins of the machine's deb entries (deb822 stanzas of
# sources.list.d/*.sources, one-line entries of sources.list and sources.list.d/*.list).
DEBSRC=/etc/apt/sources.list.d/comfort-irl-deb-src
add_deb_src() {
  local f tmp; tmp=$(mktemp)
  for f in /etc/apt/sources.list.d/*.sources; do
    [ -f "$f" ] && [ "$f" != "$DEBSRC.sources" ] || continue
    # a stanza (blank-line separated) whose Types has deb, not Enabled: no: the same with Types: deb-src
    awk 'BEGIN { RS = ""; FS = "\n" }
      { out = ""; deb = 0; off = 0
        for (i = 1; i <= NF; i++) {
          line = $i
          if (line ~ /^#/) continue
          if (tolower(line) ~ /^types:/) { if (line ~ /[: ]deb( |$)/) deb = 1; continue }
          if (tolower(line) ~ /^enabled:[ \t]*no/) off = 1
          out = out line "\n"
        }
        if (deb && !off) printf "Types: deb-src\n%s\n", out }' "$f" >>"$tmp"
  done
  [ -s "$tmp" ] && install -m 644 "$tmp" "$DEBSRC.sources"
  : >"$tmp"
  for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
    [ -f "$f" ] && [ "$f" != "$DEBSRC.list" ] || continue
    sed -n 's/^[[:space:]]*deb[[:space:]]/deb-src /p' "$f" >>"$tmp"
  done
  [ -s "$tmp" ] && install -m 644 "$tmp" "$DEBSRC.list"
  rm -f "$tmp"
  [ -e "$DEBSRC.sources" ] || [ -e "$DEBSRC.list" ]
}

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
    if ! out=$(cd "$WORK/src" && apt-get source -qq torcs 2>&1); then
      case "$out" in *deb-src*) ;; *) skip "apt-get source torcs failed: $(echo "$out" | tail -n 1)" ;; esac
      [ "$(id -u)" -eq 0 ] || skip "apt-get source torcs: the apt sources need deb-src lines (run as root to add them)"
      add_deb_src || skip "apt-get source torcs: no deb entries in /etc/apt to derive deb-src lines from"
      echo "TORCS step: added deb-src lines in $DEBSRC.* (from this machine's deb entries)"
      apt-get update -qq >/dev/null 2>&1 || skip "apt-get update with the deb-src lines failed"
      out=$(cd "$WORK/src" && apt-get source -qq torcs 2>&1) \
        || skip "apt-get source torcs failed with deb-src lines: $(echo "$out" | tail -n 1)"
    fi
    TORCS_SRC=$(ls -d "$WORK"/src/torcs-1.3.7*/ | head -1)
  fi
fi
export TORCS_SRC
set -e
echo "TORCS source: $TORCS_SRC"
$BIN/comfort-irl torcs build --dir "$WORK/local" --torcs-src "$TORCS_SRC"
$BIN/comfort-irl torcs export-track zcourse --dir "$WORK/local"
$BIN/python -m pytest -q -m torcs tests/torcs
