#!/usr/bin/env bash
# Reproduce the shipped weights and the simulated Table II from scratch, on this CPU:
#
#   bash scripts/reproduce_models.sh
#
# took 39 min 19 s on this 2-core machine (shared with other jobs) on 2026-12-14, with the
# simulator of that evening (SIM_MODEL_VERSION 5, lab profile); that run also fitted a second set
# of heads on the fp16 encoders (~5 min), which this script no longer does. SIM_SRC=DIR simulates
# with the package sources unpacked in DIR (e.g. `git archive COMMIT radar_repr_ros | tar -x -C DIR`)
# so the bags come from one fixed simulator commit while the working tree moves on.
#
# 1. simulate: aisles training bags (seeds 100-199, the paper rows' only data, as in the paper),
#    unlabelled wall + target bags for the RD+RA encoder (seeds 210-249 / 260-299: their labels
#    are never read), wall + target head-fitting bags (seeds 200-209 / 250-259, then 600-629 /
#    550-579 beyond the first 10 of each) and wall + target
#    held-out evaluation bags (seeds 300-399); the demo's seeds 1-3 are never used. Two
#    simulate processes at a time.
# 2. cache: the DSP runs once per bag into memory-mapped arrays (bags/reproduce/cache).
# 3. train the paper's four encoders (RD, RA, chirp, chirp+FFT) on the aisles bags and ours,
#    RD+RA (both maps as two channels, two decoders, the peak-weighted reconstruction
#    PEAK_RD_RA), on aisles + the unlabelled wall and target bags; GECO, a time budget each,
#    early stopping on a validation split; held-out maps only for the report.
# 4. fit the heads (500 epochs, 5/6 : 1/6 contiguous segments; the target heads learn only from
#    frames whose RA map shows the reflector at its MOCAP cell, HEAD_TRAIN_FRAMES=all for the
#    paper's every-frame rule) on the head-fitting bags, on the fp32 encoder; store each encoder
#    as fp32 and as fp16.
# 5. ship: the fp16 encoders + the heads into radar_repr_ros/weights/ (SHIP=0: package untouched).
# 6. evaluate Table II on the held-out bags with the fp32 and the shipped fp16 weights, both
#    protocols (radar-repr protocols) with the shipped weights, bench the
#    encoders, and write bags/reproduce/summary.{md,json} (Table II, reconstruction MSE, active
#    latent dims, bandwidth, training frames/s, wall time) plus Fig. 6 / Fig. 7 PNGs.
#
# Sizes (environment overrides): AISLES_BAGS x AISLES_FRAMES, HEAD_BAGS x HEAD_FRAMES (each of wall
# and target), EVAL_BAGS x EVAL_FRAMES, MINUTES_<KIND> per encoder, THREADS. Re-running reuses
# finished bags, cache entries and (RESUME=1) training checkpoints. PILOT=1 writes to
# bags/pilot with evaluation seeds 400-499, so sizing runs never look at the evaluation seeds.
# HEADS_ONLY=1 keeps the trained encoders of a previous run (weights_fp32/, weights_fp16/, models/)
# and redoes steps 4-6 only: a change to the heads' recipe, ~10 min instead of ~45.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
set +u
source scripts/bootstrap.sh >/dev/null
set -u

PILOT=${PILOT:-0}
OUT=${OUT:-bags/reproduce}
EVAL_SEED0=300
if [[ $PILOT == 1 ]]; then OUT=${OUT/reproduce/pilot}; EVAL_SEED0=400; SHIP=0; fi
AISLES_BAGS=${AISLES_BAGS:-8};  AISLES_FRAMES=${AISLES_FRAMES:-200}
# 40 + 40 head bags: on the pilot, 10 -> 40 labelled target recordings took the held-out target
# angle from 0.117 to 0.096 rad (docs/representation.md)
HEAD_BAGS=${HEAD_BAGS:-40};     HEAD_FRAMES=${HEAD_FRAMES:-100}
EVAL_BAGS=${EVAL_BAGS:-3};      EVAL_FRAMES=${EVAL_FRAMES:-100}
MINUTES_RD=${MINUTES_RD:-6}; MINUTES_RA=${MINUTES_RA:-6}
MINUTES_CHIRP=${MINUTES_CHIRP:-6}; MINUTES_CHIRP_FFT=${MINUTES_CHIRP_FFT:-6}
MINUTES_RD_RA=${MINUTES_RD_RA:-8}
UNLAB_BAGS=${UNLAB_BAGS:-4};    UNLAB_FRAMES=${UNLAB_FRAMES:-100}
# the RD+RA encoder's peak weight (radar-repr train --peak-weight; scripts/rd_ra_experiment.sh)
# and its keypoints (--keypoints: the RA map's strongest point as latent coordinates; docs/
# representation.md)
PEAK_RD_RA=${PEAK_RD_RA:-300}
KEYPOINTS_RD_RA=${KEYPOINTS_RD_RA:-1}
HEAD_EPOCHS=${HEAD_EPOCHS:-500}
HEAD_TRAIN_FRAMES=${HEAD_TRAIN_FRAMES:-visible}
HEADS_ONLY=${HEADS_ONLY:-0}
BATCH=${BATCH:-16}
# Adam lr: the paper's 1e-4 is for 10k epochs; this CPU budget allows ~1/1000 of that, and in a
# pilot (aisles seeds 100-101, heads fitted on seeds 200-201 and 250-251, 3 min of RD training)
# 1e-3 gave lower head validation RMSE on every task than 1e-4 (velocity 0.051 vs 0.140 m/s,
# distance 0.55 vs 0.70 m). The evaluation seeds played no part in the choice.
LR=${LR:-1e-3}
THREADS=${THREADS:-2}
SHIP=${SHIP:-1}
RESUME=${RESUME:-0}
CACHE=$OUT/cache
mkdir -p "$OUT/bags" "$OUT/models" "$OUT/logs"
export RADAR_REPR_CACHE=$CACHE
start=$(date +%s)
stamp() { echo "[$(date -u +%H:%M:%S) +$(( $(date +%s) - start ))s] $*"; }

# --- 1. simulate -------------------------------------------------------------------------------
jobs_file=$OUT/logs/simulate.jobs
: > "$jobs_file"
add() {  # scenario seed frames name
  echo "$1 $2 $3 $OUT/bags/$4" >> "$jobs_file"
}
for ((i = 0; i < AISLES_BAGS; i++)); do add aisles $((100 + i)) "$AISLES_FRAMES" "aisles_$((100 + i))"; done
for ((i = 0; i < UNLAB_BAGS; i++)); do
  add wall $((210 + i)) "$UNLAB_FRAMES" "unlab_wall_$((210 + i))"
  add target $((260 + i)) "$UNLAB_FRAMES" "unlab_target_$((260 + i))"
done
head_seed() {  # base-for-the-first-10 base-beyond i: 200-209 then 600..., 250-259 then 550...
  if (($3 < 10)); then echo $(($1 + $3)); else echo $(($2 + $3 - 10)); fi
}
for ((i = 0; i < HEAD_BAGS; i++)); do
  s=$(head_seed 200 600 "$i"); add wall "$s" "$HEAD_FRAMES" "head_wall_$s"
  s=$(head_seed 250 550 "$i"); add target "$s" "$HEAD_FRAMES" "head_target_$s"
done
for ((i = 0; i < EVAL_BAGS; i++)); do
  add wall $((EVAL_SEED0 + i)) "$EVAL_FRAMES" "eval_wall_$((EVAL_SEED0 + i))"
  add target $((EVAL_SEED0 + 50 + i)) "$EVAL_FRAMES" "eval_target_$((EVAL_SEED0 + 50 + i))"
done
stamp "simulate $(wc -l < "$jobs_file") bags, 2 at a time"
# a finished bag (metadata.yaml present) made by the same recipe is reused; simulate writes atomically
# SIM_SRC (see the header): its sources go first on sys.path (`python -m` would put the cwd first).
export SIM_SRC=${SIM_SRC:-}
xargs -P 2 -L 1 bash -c 'b=$3; if [[ -f $b/metadata.yaml ]]; then echo "reuse $b"; else
  python -c "import sys; sys.path.insert(0, \"${SIM_SRC:-.}\"); from radar_repr_ros.cli.main import main; sys.exit(main())" \
    simulate --scenario $0 --seed $1 --frames $2 --out $b --overwrite --quiet; fi' < "$jobs_file"
stamp "simulation done"
AISLES=$(ls -d "$OUT"/bags/aisles_* | sort)
UNLAB=$(ls -d "$OUT"/bags/unlab_* | sort)
HEADS=$(ls -d "$OUT"/bags/head_* | sort)
EVAL=$(ls -d "$OUT"/bags/eval_* | sort)

# --- 2.-5. cache, train, heads, weights (fp32 and the fp16 encoders that ship) ------------------
# The heads are fitted on the fp32 encoder; the shipped set is the fp16 encoder with those same
# heads (storage rounding alone moved Table II's RMSEs by <= 0.07 %; refitting the heads on the
# fp16 encoder instead moved them by up to 4.5 %: that is head-fitting noise, not precision).
declare -A MINUTES=([rd]=$MINUTES_RD [ra]=$MINUTES_RA [chirp]=$MINUTES_CHIRP [chirp_fft]=$MINUTES_CHIRP_FFT [rd_ra]=$MINUTES_RD_RA)
W32=$OUT/weights_fp32
W16=$OUT/weights_fp16
resume=(--overwrite)  # a re-run replaces the previous models; RESUME=1 continues them
[[ $RESUME == 1 ]] && resume=(--resume)
for kind in rd ra chirp chirp_fft rd_ra; do
  dir=$OUT/models/$kind
  if [[ -f $W16/${kind}_heads.safetensors && $RESUME == 1 ]]; then stamp "reuse $kind"; continue; fi
  if [[ $HEADS_ONLY == 1 ]]; then
    for f in "$W32/${kind}_encoder.safetensors" "$W16/${kind}_encoder.safetensors"; do
      [[ -f $f ]] || { echo "reproduce_models: HEADS_ONLY=1 needs $f from a full run" >&2; exit 1; }
    done
    stamp "keep the trained $kind encoder (HEADS_ONLY=1)"
  else
    stamp "train $kind (budget ${MINUTES[$kind]} min)"
    data=$AISLES; extra=()
    if [[ $kind == rd_ra ]]; then data="$AISLES $UNLAB"; extra=(--peak-weight "$PEAK_RD_RA" --keypoints "$KEYPOINTS_RD_RA"); fi
    radar-repr train "$kind" $data "${extra[@]}" --out "$dir" --epochs 1000 --max-minutes "${MINUTES[$kind]}" \
      --batch-size "$BATCH" --lr "$LR" --patience 8 --threads "$THREADS" --cache "$CACHE" --report-bags $EVAL --seed 0 \
      "${resume[@]}" --quiet | tee "$OUT/logs/train_$kind.log"
    python -m radar_repr_ros.models.reproduce pack "$kind" "$dir" "$W32" "$W16"
  fi
  stamp "fit heads $kind"
  radar-repr fit-heads "$kind" $HEADS --encoder "$W32/${kind}_encoder.safetensors" \
    --out "$W32/${kind}_heads.safetensors" --overwrite --epochs "$HEAD_EPOCHS" --seed 0 --threads "$THREADS" \
    --train-frames "$HEAD_TRAIN_FRAMES" --cache "$CACHE" --quiet | tee "$OUT/logs/heads_$kind.log"
  cp "$W32/${kind}_heads.safetensors" "$W16/"
done
if [[ $SHIP == 1 ]]; then
  cp "$W16"/*.safetensors radar_repr_ros/weights/
  stamp "shipped $(du -ch radar_repr_ros/weights/*.safetensors | tail -1 | cut -f1) to radar_repr_ros/weights/"
fi

# --- 6. Table II, bench, summary -----------------------------------------------------------------
stamp "evaluate (fp32)"
radar-repr evaluate $EVAL --weights-dir "$W32" --out "$OUT/table2_fp32" --quiet | tee "$OUT/logs/eval_fp32.log"
stamp "evaluate (fp16, as shipped)"
radar-repr evaluate $EVAL --weights-dir "$W16" --out "$OUT/table2" --quiet | tee "$OUT/logs/eval_fp16.log"
stamp "both protocols (paper split + the default held-out seeds 1700-1705 / 1750-1755), shipped weights"
radar-repr protocols --weights-dir "$W16" --out "$OUT/protocols" --bags-dir "$OUT/protocols_bags" \
  --quiet | tee "$OUT/logs/protocols.log"
stamp "reconstruction peak hits on the held-out target bags (every VAE with an RA decoder)"
vaes=()
for kind in ra chirp chirp_fft rd_ra; do vaes+=(--vae "$kind:$OUT/models/$kind/${kind}_vae.safetensors"); done
python scripts/peak_hits.py $(ls -d "$OUT"/protocols_bags/heldout/target_* | sort) "${vaes[@]}" --cache "$CACHE" \
  --json "$OUT/peak_hits.json" --png "$OUT/peak_hits.png" | tee "$OUT/logs/peak_hits.log"
radar-repr bench encoder --json "$OUT/bench_encoder.json" | tee "$OUT/logs/bench_encoder.log" || true
end=$(date +%s)
python -m radar_repr_ros.models.reproduce summary "$OUT" --wall-seconds $((end - start))
stamp "done in $(( (end - start) / 60 )) min $(( (end - start) % 60 )) s; summary: $OUT/summary.md"
