#!/usr/bin/env bash
# ctest diffusion.programs_smoke: fec_train_codec and fec_train_vdm end to end at toy budgets
# (a few steps; the figures mean nothing): each writes what its header says, fec_train_vdm
# resumes from its checkpoint and trains the ablation, and bad input is an error that names it.
#   smoke_test.sh <fec_train_codec> <fec_train_vdm>
set -euo pipefail
codec=$1 vdm=$2
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "smoke_test: $*" >&2; exit 1; }
has() { [ -s "$1" ] || fail "missing or empty: $1"; }

"$codec" --out "$dir/codec" --steps 6 --episodes 1 --stride 20 --batch 4 > "$dir/codec.log" 2>&1 ||
  { cat "$dir/codec.log"; fail "fec_train_codec failed"; }
for f in codec.safetensors reconstructions.png summary.json; do has "$dir/codec/$f"; done
grep -q '"heldout_psnr"' "$dir/codec/summary.json" || fail "codec summary lacks heldout_psnr"

run_vdm() { "$vdm" --codec "$dir/codec/codec.safetensors" --episodes 1 --heldout 1 --batch 2 --sample-steps 2 \
  --checkpoint-every 2 "$@"; }
run_vdm --out "$dir/vdm" --steps 2 > "$dir/vdm.log" 2>&1 || { cat "$dir/vdm.log"; fail "fec_train_vdm failed"; }
for f in unet.safetensors checkpoint.safetensors eval.csv summary.json strips/open_drawer.png strips/OpenSingleDoor.png; do
  has "$dir/vdm/$f"
done
[ "$(wc -l < "$dir/vdm/eval.csv")" -eq 12 ] || fail "eval.csv should have a header, 10 tasks and 'all'"
grep -q '"robot"' "$dir/vdm/summary.json" || fail "vdm summary lacks the robot-pixel PSNR"
# Resume: two more steps from the step-2 checkpoint.
run_vdm --out "$dir/vdm" --steps 4 --resume > "$dir/resume.log" 2>&1 || { cat "$dir/resume.log"; fail "resume failed"; }
grep -q "step 2 of 4" "$dir/resume.log" || { cat "$dir/resume.log"; fail "did not resume at step 2"; }
run_vdm --out "$dir/ablation" --steps 2 --no-branch > "$dir/ablation.log" 2>&1 ||
  { cat "$dir/ablation.log"; fail "ablation failed"; }
grep -q "backbone alone" "$dir/ablation.log" || fail "ablation log does not say backbone alone"
# Bad input: a codec file that does not exist, and codec flags that do not fit its weights.
if "$vdm" --codec "$dir/none.safetensors" --out "$dir/bad" > "$dir/bad.log" 2>&1; then fail "a missing codec was accepted"; fi
grep -q "none.safetensors" "$dir/bad.log" || { cat "$dir/bad.log"; fail "the error does not name the missing file"; }
if run_vdm --out "$dir/bad2" --steps 1 --latent-channels 4 > "$dir/bad2.log" 2>&1; then fail "a mismatched codec was accepted"; fi
grep -q "fec_train_vdm:" "$dir/bad2.log" || { cat "$dir/bad2.log"; fail "no error for the mismatched codec"; }
echo "smoke_test: ok"
