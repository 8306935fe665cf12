#!/usr/bin/env bash
# Refit the shipped heads under the current head recipe on the shipped encoders, then score
# Table II under both protocols once, on held-out recordings no choice was made on:
#
#   bash scripts/refit_heads.sh
#
# 1. simulate the 40 + 40 head-fitting bags (wall seeds 200-209 and 600-629, target seeds
#    250-259 and 550-579, 100 frames, lab) into bags/reproduce/protocols_bags/paper, where
#    `radar-repr protocols` looks for them (a finished bag is reused);
# 2. fit the heads of every kind on the shipped (float16) encoder: the epoch is chosen on the
#    validation segments, the paper split's test segments play no part (models/heads.py);
# 3. ship them into radar_repr_ros/weights/ (SHIP=0: package untouched, heads in $OUT/weights);
# 4. `radar-repr protocols` with those weights: the paper split, and the held-out recordings of
#    the seeds below (HELDOUT_WALL / HELDOUT_TARGET), simulated here, scored once.
#
# Held-out seeds: 1700-1705 / 1750-1755 were first simulated and scored by this script after
# the recipe was frozen. The earlier held-out sets (700-705 / 750-755, and 300-399 of
# reproduce_models.sh) were scored after recipe changes during development: their figures are
# development figures, not held-out ones.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
set +u
source scripts/bootstrap.sh >/dev/null
set -u
OUT=${OUT:-bags/reproduce}
BAGS=$OUT/protocols_bags
HEAD_EPOCHS=${HEAD_EPOCHS:-500}
THREADS=${THREADS:-2}
SHIP=${SHIP:-1}
HELDOUT_WALL=${HELDOUT_WALL:-1700-1705}
HELDOUT_TARGET=${HELDOUT_TARGET:-1750-1755}
export RADAR_REPR_CACHE=${RADAR_REPR_CACHE:-$OUT/cache}
W=$OUT/weights_refit
mkdir -p "$BAGS/paper" "$OUT/logs" "$W"
start=$(date +%s)
stamp() { echo "[$(date -u +%H:%M:%S) +$(( $(date +%s) - start ))s] $*"; }

jobs=$OUT/logs/head_bags.jobs
: > "$jobs"
for ((i = 0; i < 40; i++)); do
  if ((i < 10)); then w=$((200 + i)); t=$((250 + i)); else w=$((590 + i)); t=$((540 + i)); fi
  echo "wall $w $BAGS/paper/head_wall_$w" >> "$jobs"
  echo "target $t $BAGS/paper/head_target_$t" >> "$jobs"
done
stamp "simulate the 80 head-fitting bags (reused when present), 2 at a time"
xargs -P 2 -L 1 bash -c 'if [[ -f $2/metadata.yaml ]]; then :; else
  radar-repr simulate --scenario $0 --seed $1 --frames 100 --out $2 --quiet; fi' < "$jobs"
HEADS=$(ls -d "$BAGS"/paper/head_* | sort)

for kind in rd ra chirp chirp_fft rd_ra; do
  stamp "fit heads $kind on the shipped encoder"
  cp "radar_repr_ros/weights/${kind}_encoder.safetensors" "$W/"
  radar-repr fit-heads "$kind" $HEADS --encoder "$W/${kind}_encoder.safetensors" \
    --out "$W/${kind}_heads.safetensors" --overwrite --epochs "$HEAD_EPOCHS" --seed 0 \
    --threads "$THREADS" --train-frames visible --cache "$RADAR_REPR_CACHE" --quiet \
    | tee "$OUT/logs/refit_heads_$kind.log"
done
if [[ $SHIP == 1 ]]; then
  cp "$W"/*_heads.safetensors radar_repr_ros/weights/
  stamp "shipped the refitted heads to radar_repr_ros/weights/"
fi
stamp "both protocols: paper split + held-out seeds $HELDOUT_WALL / $HELDOUT_TARGET (scored once)"
radar-repr protocols --weights-dir "$W" --out "$OUT/protocols_refit" --bags-dir "$BAGS" \
  --wall-seeds "$HELDOUT_WALL" --target-seeds "$HELDOUT_TARGET" --quiet \
  | tee "$OUT/logs/protocols_refit.log"
end=$(date +%s)
stamp "done in $(( (end - start) / 60 )) min $(( (end - start) % 60 )) s: $OUT/protocols_refit"
