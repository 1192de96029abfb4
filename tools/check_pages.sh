#!/usr/bin/env bash
# Every page in docs/results/ that names the command it was rendered by, from
# records committed under evidence/, is rendered again and must equal the
# committed page byte for byte (CI runs this: a page out of sync fails).
# Pages rendered from the ignored runs/ folder, or naming no command, are
# listed as not re-renderable (the experiment-spec issue's remaining work).
# Usage: tools/check_pages.sh   (DEMO_SCORE_BIN: the binary, default target/debug/demo-score)
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=${DEMO_SCORE_BIN:-target/debug/demo-score}
PY=${PYTHON:-.venv/bin/python}
failed=0 checked=0 skipped=()
for page in docs/results/*.md; do
  cmd=$(grep -o -m1 '[Rr]endered by `[^`]*`' "$page" | sed 's/.*by `//; s/`$//')
  case "$cmd" in
    "demo-score bench render --root evidence/"*)
      # Rendered in place (the page names its own --out), then compared with git.
      # shellcheck disable=SC2086
      "$BIN" ${cmd#demo-score } > /dev/null || { echo "FAILED to render $page"; failed=1; continue; }
      ;;
    # The table tools that print the whole page (the others' pages carry
    # hand-written headings around the tool's tables).
    "python3 tools/scorers_table.py evidence/"*)
      args=${cmd#python3 }
      args=${args#.venv/bin/python }
      args=${args%% > *}
      # shellcheck disable=SC2086
      "$PY" $args > "$page.tmp-check" 2>/dev/null && mv "$page.tmp-check" "$page" \
        || { rm -f "$page.tmp-check"; echo "FAILED to render $page"; failed=1; continue; }
      ;;
    *) skipped+=("$page"); continue ;;
  esac
  checked=$((checked + 1))
done
if ! git diff --quiet -- docs/results; then
  echo "pages out of sync with their records:"
  git diff --stat -- docs/results
  failed=1
fi
echo "pages re-rendered from committed records: $checked; not re-renderable yet: ${#skipped[@]} (${skipped[*]})"
exit $failed
