# Shared by the tools/ scripts that rerun part of a finished bench run.

# link_run FROM TO: hard-link a finished run's demos, base policy, rollouts
# and base evaluation from FROM into a new run folder TO (once), so a bench
# node there reuses them without copying GBs or retraining.
link_run() {
  local from=$1 to=$2
  [ -d "$to" ] && return 0
  mkdir -p "$to/eval"
  cp -al "$from/demos" "$from/base" "$from/rollouts" "$to/"
  cp -al "$from/eval/base.json" "$to/eval/"
  if [ -d "$from/eval/base" ]; then cp -al "$from/eval/base" "$to/eval/"; fi
}
