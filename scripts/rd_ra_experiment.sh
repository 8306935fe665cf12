#!/usr/bin/env bash
# The RD+RA encoder (kind rd_ra) with and without the peak-weighted reconstruction, on this CPU:
#
#   bash scripts/rd_ra_experiment.sh            # PEAKS="0 30" KEYPOINTS=0 MINUTES=8
#
# 1. simulate the encoders' unlabelled bags, all three scenarios: aisles 100-107 (200 frames,
#    the paper rows' data), wall 210-213 and target 260-263 (100 frames; their labels are never
#    read), and the heads' labelled bags wall 200-205 / target 250-255 (100 frames, the recipes
#    of the shipped heads, so `radar-repr protocols` re-makes the same bags). None of these seeds
#    is an evaluation seed of `radar-repr protocols` (held-out: 700-705, 750-755; the seeds
#    600-605 / 650-655 served to compare peak weights, scripts/peak_hits.py).
# 2. per peak weight G in PEAKS: train rd_ra for MINUTES (early stopping on a 1/6 validation
#    split), fit its heads (500 epochs, the paper's 5/6 : 1/6 split), into $OUT/w_G/.
# 3. then, by hand, on the comparison seeds (600-605 wall, 650-655 target, 120 frames):
#    python scripts/peak_hits.py TARGET_BAGS --vae rd_ra:$OUT/models/rd_ra_G/rd_ra_vae.safetensors
#    radar-repr protocols --only heldout --methods radar,RD+RAVAE --weights-dir $OUT/w_G \
#        --wall-seeds 600-605 --target-seeds 650-655 --bags-dir $OUT/pb --out $OUT/prot_G
# Re-running reuses finished bags and cache entries. Everything is logged to $OUT/logs.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
set +u
source scripts/bootstrap.sh >/dev/null
set -u
OUT=${OUT:-bags/rd_ra}
PEAKS=${PEAKS:-"0 30"}
KEYPOINTS=${KEYPOINTS:-0}  # radar-repr train --keypoints (docs/representation.md)
MINUTES=${MINUTES:-8}
THREADS=${THREADS:-2}
CACHE=$OUT/cache
export RADAR_REPR_CACHE=$CACHE
mkdir -p "$OUT/bags" "$OUT/logs"
start=$(date +%s)
stamp() { echo "[$(date -u +%H:%M:%S) +$(( $(date +%s) - start ))s] $*"; }

jobs_file=$OUT/logs/simulate.jobs
: > "$jobs_file"
for i in 0 1 2 3 4 5 6 7; do echo "aisles $((100 + i)) 200 $OUT/bags/aisles_$((100 + i))" >> "$jobs_file"; done
for i in 0 1 2 3; do
  echo "wall $((210 + i)) 100 $OUT/bags/unlab_wall_$((210 + i))" >> "$jobs_file"
  echo "target $((260 + i)) 100 $OUT/bags/unlab_target_$((260 + i))" >> "$jobs_file"
done
for i in 0 1 2 3 4 5; do
  echo "wall $((200 + i)) 100 $OUT/bags/head_wall_$((200 + i))" >> "$jobs_file"
  echo "target $((250 + i)) 100 $OUT/bags/head_target_$((250 + i))" >> "$jobs_file"
done
stamp "simulate $(wc -l < "$jobs_file") bags, 2 at a time"
xargs -P 2 -L 1 bash -c 'b=$3; if [[ -f $b/metadata.yaml ]]; then echo "reuse $b"; else
  radar-repr simulate --scenario $0 --seed $1 --frames $2 --out $b --overwrite --quiet; fi' < "$jobs_file"
ENC_BAGS=$(ls -d "$OUT"/bags/aisles_* "$OUT"/bags/unlab_* | sort)
HEADS=$(ls -d "$OUT"/bags/head_* | sort)

for G in $PEAKS; do
  W=$OUT/w_$G
  mkdir -p "$W"
  stamp "train rd_ra, peak weight $G, $MINUTES min"
  radar-repr train rd_ra $ENC_BAGS --out "$OUT/models/rd_ra_$G" --epochs 1000 --max-minutes "$MINUTES" \
    --batch-size 16 --lr 1e-3 --patience 8 --threads "$THREADS" --cache "$CACHE" --seed 0 \
    --peak-weight "$G" --keypoints "$KEYPOINTS" --overwrite --quiet | tee "$OUT/logs/train_$G.log"
  cp "$OUT/models/rd_ra_$G/rd_ra_encoder.safetensors" "$W/"
  stamp "fit heads rd_ra (peak weight $G)"
  radar-repr fit-heads rd_ra $HEADS --encoder "$W/rd_ra_encoder.safetensors" \
    --out "$W/rd_ra_heads.safetensors" --overwrite --epochs 500 --seed 0 --threads "$THREADS" \
    --cache "$CACHE" --quiet | tee "$OUT/logs/heads_$G.log"
  cp -n radar_repr_ros/weights/*.safetensors "$W/"  # the shipped rows beside it
done
stamp "done training; now: python scripts/peak_hits.py and radar-repr protocols (see README)"
