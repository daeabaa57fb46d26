#!/bin/sh
# The sfp_toy program end to end, small (200 demonstrations, 200 + 100 Adam steps, 50
# rollouts: well under a second on one thread): it exits 0, prints the split, creates the
# missing output directory and writes a 640 x 320 RGB PNG there; a bad flag value exits
# non-zero and writes nothing; an --out that cannot be created exits 1 before any training.
# Usage: sfp_toy_smoke_test.sh path/to/sfp_toy
set -u
prog="$1"
tmp="${TMPDIR:-/tmp}/sfp_toy_smoke_$$"
mkdir -p "$tmp"
trap 'rm -rf "$tmp"' EXIT
fail=0
check() {  # check DESCRIPTION COMMAND...
  desc="$1"; shift
  if "$@"; then echo "ok   $desc"; else echo "FAIL $desc"; fail=1; fi
}

"$prog" --seed 3 --demos 200 --steps 200 --regression-steps 100 --rollouts 50 --out "$tmp/new/dir" >"$tmp/out" 2>&1; rc=$?
cat "$tmp/out"
check "exits 0 (got $rc)" test "$rc" -eq 0
check "prints the rollouts' split" grep -q '^SFP rollouts: *right [0-9.]*, left [0-9.]*, between [0-9.]*$' "$tmp/out"
check "prints the regression's mid-course x" grep -q '^MSE regression: mid-course x' "$tmp/out"
png="$tmp/new/dir/sfp_toy.png"
check "writes DIR/sfp_toy.png" test -s "$png"
# PNG signature, then the IHDR chunk: width 640, height 320, bit depth 8, colour type 2 (RGB).
head_hex=$(od -An -tx1 -N26 "$png" 2>/dev/null | tr -d ' \n')
check "a 640 x 320 8-bit RGB PNG (header $head_hex)" \
  test "$head_hex" = "89504e470d0a1a0a0000000d4948445200000280000001400802"

"$prog" --rollouts 0 --out "$tmp/bad" >"$tmp/out" 2>&1; rc=$?
check "--rollouts 0 is refused (exit $rc)" test "$rc" -ne 0
check "and writes nothing" test ! -e "$tmp/bad"

: >"$tmp/file"
"$prog" --out "$tmp/file/sub" >"$tmp/out" 2>&1; rc=$?
check "an --out that cannot be a directory exits 1 (got $rc)" test "$rc" -eq 1
check "naming --out" grep -q '^sfp_toy: --out: ' "$tmp/out"
check "before training (no split printed)" sh -c "! grep -q 'SFP rollouts' '$tmp/out'"
exit $fail
