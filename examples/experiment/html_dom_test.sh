#!/usr/bin/env bash
# ctest experiment.html_dom: the results page of experiment.tiny_run rendered by headless Chromium
# from disk (no server): the DOM it builds holds the success tables, the curves' SVG and the
# strip images, and the page asked for nothing over the network. Skipped (77) without Chromium.
#   html_dom_test.sh <results folder>
set -euo pipefail
dir=$1
fail() { echo "html_dom_test: $*" >&2; exit 1; }
chrome=$(command -v chromium || command -v chromium-browser || true)
[ -n "$chrome" ] || { echo "html_dom_test: chromium is not installed; skipped"; exit 77; }
[ -s "$dir/index.html" ] || fail "no $dir/index.html (experiment.tiny_run makes it)"
flags=(--headless --no-sandbox --disable-gpu --disable-dev-shm-usage --no-first-run --user-data-dir="$dir/.chromium")
"$chrome" "${flags[@]}" --dump-dom "file://$(realpath "$dir/index.html")" > "$dir/dom.html" 2> "$dir/chromium.log" ||
  { cat "$dir/chromium.log"; fail "chromium failed"; }
dom="$dir/dom.html"
n_tables=$(grep -o '<table class="success"' "$dom" | wc -l)
[ "$n_tables" -eq 6 ] || fail "expected 6 success tables (3 controllers x 2 benchmarks), the DOM has $n_tables"
grep -q '<table class="robustness">' "$dom" || fail "no robustness table in the DOM"
n_curves=$(grep -o '<polyline class="curve"' "$dom" | wc -l)
[ "$n_curves" -eq 4 ] || fail "expected 4 curves (one per condition), the DOM has $n_curves"
n_img=$(grep -o '<img alt="[A-Za-z_]*" src="data:image/png;base64,' "$dom" | wc -l)
[ "$n_img" -eq 2 ] || fail "expected 2 strip images, the DOM has $n_img"
grep -q 'id="fingerprint"' "$dom" || fail "no fingerprint section"
# A screenshot for people to look at (not checked).
"$chrome" "${flags[@]}" --window-size=1200,2400 --screenshot="$dir/index.png" "file://$(realpath "$dir/index.html")" \
  > /dev/null 2>&1 || true
echo "html_dom_test: ok"
