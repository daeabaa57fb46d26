#!/usr/bin/env bash
# Runs every libFuzzer target of build/fuzz for a bounded time each (default: 60 s or 1,000,000
# executions, whichever comes first), from its checked-in seed corpus (tests/fuzz/corpus/<name>;
# new inputs go to a temporary folder, never into the repository). Any crash, leak, timeout or
# sanitizer report fails the run and leaves the input under the temporary folder's artifacts/.
#   run_fuzzers.sh <build folder> [seconds]
set -euo pipefail
build=$1 seconds=${2:-60}
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
work=$(mktemp -d)
status=0
for exe in "$build"/tests/fuzz/fuzz_*; do
  [ -x "$exe" ] || continue
  name=$(basename "$exe"); name=${name#fuzz_}
  mkdir -p "$work/$name" "$work/artifacts"
  log="$work/$name.log"
  if ASAN_OPTIONS=detect_leaks=1 "$exe" -max_total_time="$seconds" -runs=1000000 -rss_limit_mb=2048 -timeout=10 \
       -print_final_stats=1 -artifact_prefix="$work/artifacts/$name-" "$work/$name" "$here/corpus/$name" > "$log" 2>&1; then
    runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
    echo "fuzz_$name: ok, $runs executions in at most $seconds s"
  else
    status=1
    echo "fuzz_$name: FAILED (log and input below)"
    tail -40 "$log"
    ls -la "$work/artifacts"
  fi
done
[ "$status" -eq 0 ] && rm -rf "$work"
exit "$status"
