#!/usr/bin/env bash
# Issue 21's study (eval/results/coco-start-study.md): COCO-started Yolo-Fastest 1.1 / 1.1-xl,
# today's cpu tinyyolo and YOLOv8n from its yaml, each at 10 and 30 CPU minutes, on one split
# of both shared real sets (the split is content-keyed: every run below makes the same one).
# About 6 h on 2 CPU cores. Needs the `peer` extra for YOLOv8n (make bench-coco installs it).
#   bash benchmarks/coco_start_study.sh [SHARED=../shared] [WORK=/tmp/negobs-coco-start]
set -euo pipefail
SHARED=${SHARED:-../shared}
WORK=${WORK:-/tmp/negobs-coco-start}
PY=${PY:-.venv/bin/python}
NEGOBS=${NEGOBS:-.venv/bin/negobs}
DS="$SHARED/datasets/chitholian-potholes-665 $SHARED/datasets/brazil-highways-potholes"
W=$SHARED/weights/yolo-fastest-1.1
WEIGHTS="--weights fastest=$W/yolo-fastest-1.1.weights --weights fastest_xl=$W/yolo-fastest-1.1-xl.weights"
R=eval/results
SETS="chitholian-potholes-665 brazil-highways-potholes"
copy_split() { mkdir -p "$1"; cp -r "$WORK/10min/." "$1/"; rm -rf "$1/training" "$1/eval"; }
# YOLOv8n from its yaml, MINUTES at the family's 320 px, in one process with that family's model
peer() {  # peer RUN_FOLDER MINUTES FAMILY
  for s in $SETS; do
    $NEGOBS export "$1/training/$3/$s/best.pt" --out "$1/$3-$s.onnx" \
      --root "$1" --test "$1/lists/test_$s.txt"
    $PY benchmarks/bench_peer.py --root "$1" --ours "$1/$3-$s.onnx" \
      --train "$1/lists/train_$s.txt" --val "$1/lists/val_$s.txt" \
      --test "$1/lists/test_$s.txt" --minutes "$2" --out $R/peer-$3-$s-"$2"min.json
  done
}
# 1. fastest and fastest_xl, 10 min each per set (this run makes the split the others reuse)
$PY benchmarks/bench_real_combos.py $DS --minutes 10 --family fastest,fastest_xl \
  --mixes singles --synthetic 0 --work "$WORK/10min" $WEIGHTS --results $R/real-photos-darknet.md
# 2. the same two for 30 min per set, same split (fastest in fastest30/: step 3 times it)
copy_split "$WORK/30min"
$PY benchmarks/bench_real_combos.py $DS --minutes 30 --family fastest_xl --mixes singles \
  --synthetic 0 --work "$WORK/30min" --reuse-data $WEIGHTS --results $R/real-photos-darknet-30min.md
copy_split "$WORK/fastest30"
$PY benchmarks/bench_real_combos.py $DS --minutes 30 --family fastest --mixes singles \
  --synthetic 0 --work "$WORK/fastest30" --reuse-data $WEIGHTS \
  --results $R/real-photos-fastest-30min.md
# 3. YOLOv8n at each budget against a COCO-started model of that budget (at 30 min `fastest`,
#    the family the Brazilian val split chose at 30 minutes)
peer "$WORK/10min" 10 fastest_xl
peer "$WORK/fastest30" 30 fastest
# 4. today's cpu tinyyolo from scratch, 10 and 30 min per set, same split
for m in 10 30; do
  copy_split "$WORK/cpu$m"
  $PY benchmarks/bench_real_combos.py $DS --minutes $m --family cpu --mixes singles \
    --synthetic 0 --work "$WORK/cpu$m" --reuse-data --results $R/real-photos-cpu-${m}min.md
done
$PY benchmarks/coco_start_summary.py --results $R
