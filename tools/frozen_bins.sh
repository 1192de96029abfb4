#!/usr/bin/env bash
# Build the frozen binaries the ALOHA evidence run names (docs/experiments.md):
# 75fc23d, the method of the pre-registered runs, and 79c8264, which completes a
# run from its records (the oracle phase), aggregates, and curates with
# --stability. Each commit is checked out in its own worktree (runs/wt-COMMIT),
# built release into this checkout's target/ with this checkout's native tools
# (absolute paths, so every build sees the same environment and the
# dependencies, most of the build, compile once for all of them), and copied to
# runs/bin/demo-score-COMMIT. A binary already there is kept. This checkout's
# own crates are then cleaned from target/: `cargo build --release` builds them again.
# Usage: tools/frozen_bins.sh [COMMIT ...]   (after `make setup`)
# Then run a spec with the frozen binary, e.g. (each record names its commit):
#        nice runs/bin/demo-score-79c8264 experiment run experiments/aloha-insertion-cpu.toml
# (a binary from before `experiment` existed runs the spec's benches as
# `bench --task … --mixture … --methods … --out evidence`).
set -eu
cd "$(dirname "$0")/.."
[ -f .venv/.installed ] || { echo "run \`make setup\` first" >&2; exit 1; }
root=$(pwd)
commits=("$@")
[ $# -gt 0 ] || commits=(75fc23d 79c8264)
# What .cargo/config.toml sets relative to each worktree, set here once
# (the environment wins over [env]): a changed path would rebuild HDF5 and
# tch's C++ wrapper.
export CMAKE="$root/.venv/bin/cmake" DEMO_SCORE_PYTHON="$root/.venv/bin/python" \
  LIBTORCH="$root/.deps/libtorch" LIBTORCH_CXX11_ABI=1 \
  MUJOCO_DYNAMIC_LINK_DIR="$root/.deps/mujoco/lib" CARGO_TARGET_DIR="$root/target"
mkdir -p runs/bin
git worktree prune
# `cargo clean` of a checkout's own crates (DIR's workspace members), leaving
# the shared dependencies: those crates have the same names and versions in
# every commit, and cargo checks a path crate's freshness against the files it
# was last built from (another worktree's), so an unchanged one would count as
# fresh and the build would link the other commit's copy.
clean_own_crates() {
  local members
  members=$(cd "$1" && cargo metadata --no-deps --format-version 1 | python3 -c \
    'import json, sys; print(" ".join("-p " + p["name"] for p in json.load(sys.stdin)["packages"]))')
  # shellcheck disable=SC2086
  (cd "$1" && cargo clean --release $members)
}
for c in "${commits[@]}"; do
  bin="runs/bin/demo-score-$c"
  wt="runs/wt-$c"
  [ -d "$wt" ] || git worktree add --detach "$wt" "$c"
  # The binary finds the venv, gym-aloha's scenes and the tools through
  # paths fixed at compile time under its own checkout (CARGO_MANIFEST_DIR):
  # the worktree's, so they point at this checkout's from there.
  for d in .deps .venv .venv-ref; do
    [ -e "$root/$d" ] && [ ! -e "$wt/$d" ] && ln -s "$root/$d" "$wt/$d"
  done
  [ -x "$bin" ] && { echo "kept $bin"; continue; }
  echo "building $c ($(date -u))"
  clean_own_crates "$wt"
  (cd "$wt" && cargo build --release -p demo-score)
  cp target/release/demo-score "$bin.tmp-$$"
  mv "$bin.tmp-$$" "$bin"
  echo "built $bin"
done
# And this checkout's, for the same reason: its next build compiles them.
clean_own_crates .
echo "then: nice runs/bin/demo-score-COMMIT experiment run experiments/SPEC.toml (or its bench flags, for a binary older than experiment)"
