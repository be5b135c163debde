#!/usr/bin/env bash
# Issue 17's tables (docs/fidelity.md): every row trained by the same command and budget, then one
# emotive-eval run over all of them on the test split (and one on the val split, where sigma is chosen).
#
#   [ONLY="row ..."] [MAX_MINUTES=M] [UNTIL=TIME] [TEST_SAMPLES=N] [VAL_SAMPLES=N] scripts/fidelity_runs.sh DATA OUT STEPS [JOBS]
#   e.g. scripts/fidelity_runs.sh out/data/synth96x128 out/fidelity 100 2
#
# DATA: an emotive-generate dataset (train_cpu_small's: 60 x 20 samples at 96 x 128, seed 0);
# STEPS: the OneCycle length of every run; JOBS: runs side by side (1 torch thread + 1 loader each);
# ONLY: train these rows only (default: all); TEST_SAMPLES / VAL_SAMPLES: evaluate that many samples
# per split, evenly spread (default: all; 0 skips the split). MAX_MINUTES: each run stops cleanly
# after that many minutes and the next call resumes it (OUT/<row>/checkpoint_last.pt), so a 2,000-step
# table can span several sessions. UNTIL (a time `date -d` reads, e.g. 21:45): no run goes past
# it (a run that would get less than 5 minutes is not started). A row is done when its log says it
# reached STEPS; only done rows are evaluated, and only once every selected row is done.
set -euo pipefail
DATA=${1:?DATA}
OUT=${2:?OUT}
STEPS=${3:?STEPS}
JOBS=${4:-2}
PY=${PYTHON:-python}
mkdir -p "$OUT"

# name  --set overrides (on train_cpu_small)
ROWS=$(cat <<'EOF'
emotive_old model.temporal_offset=key_time model.first_block=zeros model.kymo_sigma=0.012
emotive_centres model.temporal_offset=centres model.first_block=zeros model.kymo_sigma=0.012
emotive_remap model.temporal_offset=centres model.first_block=remap model.kymo_sigma=0.012
emotive_exclude model.temporal_offset=centres model.first_block=exclude model.kymo_sigma=0.012
uniform model.variant=uniform model.kymo_sigma=0.012
spatial model.variant=spatial
sigma_10 model.kymo_sigma=10.0 model.first_block=remap
sigma_1 model.kymo_sigma=1.0 model.first_block=remap
sigma_2 model.kymo_sigma=2.0 model.first_block=remap
sigma_0.5 model.kymo_sigma=0.5 model.first_block=remap
EOF
)
# the values the 2,000-step tables were trained with (docs/fidelity.md), pinned: the main table at
# kymo_sigma 0.012 (10 us), the sigma rows at first_block remap; the sigma ablation's 10 us row (the
# paper's "10" read in microseconds, 10 / 833.3 us per bin = 0.012 bins, no blur) is emotive_remap

row_done() { grep -qs "(steps)" "$OUT/$1.log"; }  # its run reached STEPS

train_row() {
  local name=$1; shift
  local sets=()
  for kv in "$@"; do sets+=(--set "$kv"); done
  row_done "$name" && return 0
  local more=()
  [ -f "$OUT/$name/checkpoint_last.pt" ] && more+=(--resume)
  local minutes=${MAX_MINUTES:-}
  if [ -n "${UNTIL:-}" ]; then
    local until_s; until_s=$(date -d "$UNTIL" +%s)
    # a clock time already past today means tomorrow's (UNTIL=00:50 given at 22:30)
    [ "$until_s" -lt "$(date +%s)" ] && until_s=$(date -d "tomorrow $UNTIL" +%s)
    local left=$(( (until_s - $(date +%s)) / 60 ))
    [ "$left" -lt 5 ] && { echo "not started $name: $UNTIL is too close"; return 0; }
    if [ -z "$minutes" ] || [ "$left" -lt "$minutes" ]; then minutes=$left; fi
  fi
  [ -n "$minutes" ] && more+=(--max-minutes "$minutes")
  OMP_NUM_THREADS=1 "$PY" -m emotive_core.train --config train_cpu_small --data "$DATA" --out "$OUT/$name" \
    --steps "$STEPS" --threads 1 --no-progress "${more[@]}" "${sets[@]}" >> "$OUT/$name.log" 2>&1
  if row_done "$name"; then
    echo "trained $name"
  else
    echo "paused $name: $(grep 'stopped at step' "$OUT/$name.log" | tail -1)"
  fi
}
export -f row_done train_row
export OUT DATA STEPS PY MAX_MINUTES UNTIL
if [ -n "${ONLY:-}" ]; then
  ROWS=$(echo "$ROWS" | grep -E "^($(echo "$ONLY" | tr ' ' '|')) ")
fi
[ -z "$ROWS" ] || echo "$ROWS" | xargs -P "$JOBS" -L 1 bash -c 'train_row "$@"' _

for name in $(echo "$ROWS" | cut -d' ' -f1); do
  row_done "$name" || { echo "not evaluated yet: $name is not done (run this again)"; exit 0; }
done
ckpts=()
for log in "$OUT"/*.log; do
  name=$(basename "$log" .log)
  row_done "$name" || continue
  ckpts+=(--checkpoint "$name=$OUT/$name/model.pt")
done
for split in test val; do
  n=$([ "$split" = test ] && echo "${TEST_SAMPLES:-}" || echo "${VAL_SAMPLES:-}")
  [ "$n" = 0 ] && continue
  OMP_NUM_THREADS=2 "$PY" -m emotive_core.evaluate "${ckpts[@]}" --baseline zero --data "$DATA" \
    --split "$split" --out "$OUT/eval_$split" --threads 2 --num-vis 0 --no-progress ${n:+--max-samples "$n"}
done
