# Sourced by the CI scripts: what a step that cannot run does. Outside CI it says SKIPPED and
# succeeds; under CI (any CI value but empty, 0 or false: CI=1 and CI=True too, as
# tests/scr/conftest.py reads it) it fails with the reason: a CI step that cannot run is a red CI.
ci_skip() {  # ci_skip STEP REASON...: SKIPPED (exit 0) outside CI, FAILED (exit 1) on CI
  local step=$1; shift
  case "$(printf %s "${CI:-}" | tr '[:upper:]' '[:lower:]')" in
    ""|0|false) echo "SKIPPED: $step step: $*"; exit 0 ;;
  esac
  echo "FAILED: $step step: $* (under CI a step that cannot run fails)" >&2
  exit 1
}
