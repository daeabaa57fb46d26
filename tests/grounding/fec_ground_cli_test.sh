#!/bin/sh
# fec-ground's command-line contract (issue 13): an unknown flag exits 2 with a JSON error;
# --grounding lines carry the input line number and the command; --errors-to-stdout writes
# successes and failures to one stream in input order; a 1 MB command gives a short error
# line; --explain says why. Usage: fec_ground_cli_test.sh path/to/fec-ground
set -u
prog="$1"
tmp="${TMPDIR:-/tmp}/fec_ground_cli_$$"
mkdir -p "$tmp"
trap 'rm -rf "$tmp"' EXIT
fail=0
check() {  # check DESCRIPTION COMMAND...
  desc="$1"; shift
  if "$@"; then echo "ok   $desc"; else echo "FAIL $desc"; fail=1; fi
}

"$prog" --no-such-flag </dev/null >"$tmp/out" 2>"$tmp/err"; rc=$?
check "unknown flag exits 2 (got $rc)" test "$rc" -eq 2
check "unknown flag gives a JSON usage error" grep -q '^{"error":"usage","message":"fec-ground: .*no-such-flag' "$tmp/err"

printf 'open the drawer\n\nthe drawer is open, please shut it\nmake me a sandwich\n' |
  "$prog" --seed open_drawer:0 --grounding --errors-to-stdout >"$tmp/out" 2>"$tmp/err"; rc=$?
check "a failed command exits 1 (got $rc)" test "$rc" -eq 1
check "one stream: three lines on stdout" test "$(wc -l <"$tmp/out")" -eq 3
check "nothing on stderr with --errors-to-stdout" test ! -s "$tmp/err"
check "line 1 is the success" sh -c "sed -n 1p '$tmp/out' | grep -q '\"command\":\"open the drawer\".*\"line\":1,'"
check "line 3 is the refused closing (precondition, not open_drawer)" \
  sh -c "sed -n 2p '$tmp/out' | grep -q '\"candidates\":\\[\"close_drawer\"\\].*\"error\":\"precondition\",\"line\":3,'"
check "line 4 is unrecognised" sh -c "sed -n 3p '$tmp/out' | grep -q '\"error\":\"unrecognised\",\"line\":4,'"

head -c 1048576 /dev/zero | tr '\0' 'x' >"$tmp/big"
{ printf 'close the drawer '; cat "$tmp/big"; printf '\n'; } | "$prog" --seed open_drawer:0 >"$tmp/out" 2>"$tmp/err"
bytes=$(wc -c <"$tmp/err")
check "a 1 MB command gives a bounded error line ($bytes bytes)" test "$bytes" -lt 2000
check "the error gives the command's size" grep -q '"command_bytes":1048593' "$tmp/err"

echo "shut the drawer" | "$prog" --seed close_drawer:0 --explain >"$tmp/out" 2>"$tmp/err"
check "--explain names the matched words, direction and conditions" \
  grep -q '"explain":{.*"conditions":\[{.*"holds":true.*"direction":{.*"to_state":"closed"' "$tmp/out"
exit $fail
