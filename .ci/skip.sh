# Sourced by the CI scripts: what a step that cannot run does. Outside CI it says SKIPPED and
# succeeds; under CI=true it fails with the reason, unless COMFORT_IRL_CI_CANNOT (a comma list of
# torcs, peers, ray) says this machine cannot run that step.
ci_cannot() {  # ci_cannot STEP: true where COMFORT_IRL_CI_CANNOT names STEP
  case ",${COMFORT_IRL_CI_CANNOT:-}," in *",$1,"*) return 0 ;; *) return 1 ;; esac
}
ci_skip() {  # ci_skip STEP REASON...: SKIPPED (exit 0) or FAILED (exit 1) as above
  local step=$1; shift
  # any CI value but empty, 0 or false counts (CI=1 and CI=True too, as tests/scr/conftest.py reads it)
  local on_ci
  case "$(printf %s "${CI:-}" | tr '[:upper:]' '[:lower:]')" in ""|0|false) on_ci=0 ;; *) on_ci=1 ;; esac
  if [ "$on_ci" = 1 ] && ! ci_cannot "$step"; then
    echo "FAILED: $step step: $* (under CI=true a skipped step fails; COMFORT_IRL_CI_CANNOT=$step marks a machine that cannot run it)" >&2
    exit 1
  fi
  echo "SKIPPED: $step step: $*"
  exit 0
}
