#!/bin/bash
# Trains bbox on the first N car-chaser train frames (default detector), then scores the final model on the test phase.
cd /work/runs/s32
D=data
for N in "$@"; do
  T=trunc/cc-$N; mkdir -p $T/img
  for f in $(ls $D/car-chaser-train/img | head -$N); do ln -sf $PWD/$D/car-chaser-train/img/$f $T/img/$f; done
  head -$N $D/car-chaser-train/groundtruth.txt > $T/groundtruth.txt
  ./cb toot --train $T --test $D/car-chaser-test --strategy bbox --runs 1 --seed 1 --eval-every 100000 --out trunc/out-$N --json > trunc/toot-$N.json 2> trunc/toot-$N.log
  ./cb detect --weights trunc/out-$N/model.safetensors --seq $D/car-chaser-test --out trunc/det-$N.csv 2>/dev/null
  echo "$N $(./cb ap --detections trunc/det-$N.csv --seq $D/car-chaser-test --json)"
done
# P_0's detections (the shipped default weights): ./cb detect --seq data/car-chaser-test --out trunc/det-0.csv
# The breakdown: python3 diag.py trunc/det-0.csv trunc/det-450.csv  (errors-at-p0-and-peak.txt)
