#!/usr/bin/env bash
# The embedded default model, end to end (emotive_core/weights/MODEL_CARD.md, "How it was made"):
#
#     scripts/train_default.sh OUT          # about 5.5 h on a 2-core CPU, 1 torch thread per stage
#
# 1. data: the sensor-like mix (driving + layered scenes, per-sequence sensor noise) at 180 x 240;
# 2. the mix model: train_cpu_mix from scratch, 2,000 steps, 96 x 128 crops;
# 3. four fine-tuning stages with label-exact random pans (`augment.pan=16`, `vflip=0.5`: no scene
#    prior to learn), each a fresh OneCycle: 1,500, 2,000, 4,000 and 4,000 steps;
# 4. scripts/publish_default.py: stamp the crops' size for `input_scale: auto` and write
#    emotive_core/weights/default.pt + .sha256.
# Every stage that finished (OUT/NAME/model.pt) is skipped and an interrupted one resumes, so the
# script can be re-run after a stop. PYTHON overrides the interpreter (default .venv/bin/python).
set -euo pipefail
OUT=${1:?usage: scripts/train_default.sh OUT}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${PYTHON:-$ROOT/.venv/bin/python}
export OMP_NUM_THREADS=1
mkdir -p "$OUT"

"$PY" -m emotive_core.data.generate "$OUT/data" --family mix --noise sensor --sensor-size fixed \
    --height 180 --width 240 --hfov-deg 70 --sequences 60 --samples-per-seq 10 --seed 0

stage() {  # stage NAME STEPS INIT [--set ...]: one emotive-train call, skipped when done
    local name=$1 steps=$2 init=$3
    shift 3
    [ -f "$OUT/$name/model.pt" ] && return 0
    local args=(--config train_cpu_mix --data "$OUT/data" --out "$OUT/$name" --steps "$steps" --threads 1 "$@")
    [ -n "$init" ] && args+=(--init "$init")
    [ -f "$OUT/$name/checkpoint_last.pt" ] && args+=(--resume)
    "$PY" -m emotive_core.train "${args[@]}"
}

PAN=(--set data.augment.pan=16 --set data.augment.vflip=0.5)
stage mix 2000 ""
stage pan1 1500 "$OUT/mix/model.pt" "${PAN[@]}"
stage pan2 2000 "$OUT/pan1/model.pt" "${PAN[@]}"
stage pan3 4000 "$OUT/pan2/model.pt" "${PAN[@]}"
stage pan4 4000 "$OUT/pan3/model.pt" "${PAN[@]}"
"$PY" "$ROOT/scripts/publish_default.py" "$OUT/pan4/model.pt" --input-size 96x128
