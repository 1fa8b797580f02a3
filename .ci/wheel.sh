#!/usr/bin/env bash
# The package as users install it: build the wheel, install it into a fresh virtual environment
# outside the checkout, and from a folder outside it run `comfort-irl tracks`, `comfort-irl config
# --profile quick` and a tiny pipeline run (the package data: tracks, profiles, schema, the
# robot's source). Everything lives in one temporary folder, removed at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m venv "$tmp/venv"
"$tmp/venv/bin/pip" install -q --upgrade pip
"$tmp/venv/bin/pip" wheel -q --no-deps -w "$tmp/dist" "$repo"
"$tmp/venv/bin/pip" install -q "torch==2.13.0"
"$tmp/venv/bin/pip" install -q -c "$repo/constraints.txt" "$tmp"/dist/comfort_irl-*.whl
cd "$tmp"
bin="$tmp/venv/bin"
"$bin/python" - <<'PY'
import comfort_irl, pathlib
root = pathlib.Path(comfort_irl.__file__).parent
assert "site-packages" in str(root), f"comfort_irl imported from {root}, not the installed wheel"
for pattern in ("sim/tracks/*.toml", "pipeline/profiles/*.toml", "analysis/*.json", "torcs/robot/*.cpp"):
    assert list(root.glob(pattern)), f"the wheel has no {pattern}"
print("wheel:", root)
PY
"$bin/comfort-irl" tracks > tracks.txt  # not piped into head: a closed pipe would fail the command
head -3 tracks.txt
grep -q "^zcourse " tracks.txt
"$bin/comfort-irl" config --profile quick > config.json
"$bin/python" -c "import json; assert json.load(open('config.json'))['profile'] == 'quick'"
# a tiny run: the quick profile with one expert, one shaped seed and two controls on one trainer
"$bin/comfort-irl" reproduce --profile quick --out run --no-progress \
  --set experts.k=1 --set shaped.seeds=[100] --set 'controls.rewards=["learned","kai"]' --set 'controls.trainers=["plain"]'
test -s run/report.html && test -s run/results.json
"$bin/comfort-irl" judge --policy run/shaped/policy_seed100 --out judged > /dev/null
test -s judged/judge.json
echo "wheel step: ok"
