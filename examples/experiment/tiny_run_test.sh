#!/usr/bin/env bash
# ctest experiment.tiny_run: fec-experiment end to end at toy budgets (two tasks, one CALVIN and
# one RoboCasa; the figures mean nothing). It checks that every output of the results layout
# (docs/experiment.md) is written, that a rerun resumes without redoing finished units, that a
# folder of another protocol is refused, and that two shards merged give the unsharded tables.
#   tiny_run_test.sh <fec-experiment> <results folder>
set -euo pipefail
exe=$1 dir=$2
fail() { echo "tiny_run_test: $*" >&2; exit 1; }
has() { [ -s "$1" ] || fail "missing or empty: $1"; }
rm -rf "$dir" "$dir.shard0" "$dir.shard1" "$dir.merged"
tiny=(--tasks open_drawer,OpenSingleDoor --demos 3 --eval-episodes 1 --robustness-episodes 1 --bc-epochs 2
      --sfp-epochs 2 --codec-steps 3 --vdm-steps 2 --sample-steps 2 --rl-steps 40 --rl-eval-every 20
      --max-steps 40 --quiet)

"$exe" --preset smoke --out "$dir" "${tiny[@]}" > "$dir.log" 2>&1 || { cat "$dir.log"; fail "the run failed"; }
grep -q "estimated" "$dir.log" || fail "no time estimate printed"
for f in protocol.json phases.json episodes.jsonl index.html tables/success.md tables/success.csv \
         tables/robustness.md tables/robustness.csv curves/bcrl_calvin.csv curves/bcrl_calvin.svg \
         strips/open_drawer.png strips/OpenSingleDoor.png models/codec.safetensors models/vdm.safetensors \
         futures/open_drawer.json; do
  has "$dir/$f"
done
# Every controller and condition has its episodes: 2 tasks x 1 episode each.
for c in BC BC+RL SFP; do
  for cond in NoFuture GTFuture GenFuture WrongFuture; do
    n=$(grep -c "\"condition\":\"$cond\",\"controller\":\"$c\".*\"transform\":\"identity\"" "$dir/episodes.jsonl" || true)
    [ "$n" -eq 2 ] || fail "$c under $cond has $n episodes, expected 2"
  done
done
grep -q '"transform":"rate(1.25)"' "$dir/episodes.jsonl" || fail "no rate-warp episodes"
grep -q "### BC+RL on RoboCasa" "$dir/tables/success.md" || fail "no BC+RL RoboCasa block"
grep -q "^GenFuture," "$dir/curves/bcrl_calvin.csv" || fail "no GenFuture curve"
grep -q '"source": "rule' "$dir/futures/open_drawer.json" || fail "the futures were not grounded by the rule reasoner"

# A rerun resumes: no unit runs again and the tables are the same.
cp "$dir/tables/success.csv" "$dir.first.csv"
"$exe" --preset smoke --out "$dir" "${tiny[@]}" > "$dir.rerun.log" 2>&1 || { cat "$dir.rerun.log"; fail "the rerun failed"; }
if grep -q "^fec-experiment: \(eval\|rl\|train\|futures\|video_diffusion\)/" "$dir.rerun.log"; then
  cat "$dir.rerun.log"; fail "the rerun redid finished units"
fi
cmp "$dir.first.csv" "$dir/tables/success.csv" || fail "the rerun changed the table"

# Another protocol in the same folder is refused, naming the field.
if "$exe" --preset smoke --out "$dir" "${tiny[@]}" --demos 4 > "$dir.bad.log" 2>&1; then fail "a changed protocol was accepted"; fi
grep -q "demos" "$dir.bad.log" || { cat "$dir.bad.log"; fail "the refusal does not name the field"; }

# Two shards, merged, give the same table as the whole run (the same seeds, the same numbers).
for i in 0 1; do
  "$exe" --preset smoke --out "$dir.shard$i" --shard "$i/2" --no-strips "${tiny[@]}" > "$dir.shard$i.log" 2>&1 ||
    { cat "$dir.shard$i.log"; fail "shard $i failed"; }
done
"$exe" --preset smoke --out "$dir.merged" --no-strips "${tiny[@]}" merge "$dir.shard0" "$dir.shard1" > "$dir.merge.log" 2>&1 ||
  { cat "$dir.merge.log"; fail "merge failed"; }
cmp "$dir/tables/success.csv" "$dir.merged/tables/success.csv" || fail "the merged shards differ from the whole run"
cmp "$dir/tables/robustness.csv" "$dir.merged/tables/robustness.csv" || fail "the merged robustness table differs"
cmp "$dir/curves/bcrl_calvin.csv" "$dir.merged/curves/bcrl_calvin.csv" || fail "the merged curves differ"
echo "tiny_run_test: ok"
