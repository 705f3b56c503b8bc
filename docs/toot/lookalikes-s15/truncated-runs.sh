#!/bin/bash
# Trains bbox on the first N car-chaser train frames, then scores the final model on the test phase with the look-alike breakdown.
cd /work/runs/s15
D=data
for N in "$@"; do
  T=trunc/cc-$N; mkdir -p $T/img
  for f in $(ls $D/car-chaser-train/img | head -$N); do ln -sf $PWD/$D/car-chaser-train/img/$f $T/img/$f; done
  head -$N $D/car-chaser-train/groundtruth.txt > $T/groundtruth.txt
  ./bin toot --train $T --test $D/car-chaser-test --strategy bbox --runs 1 --eval-every 100000 --out trunc/out-$N --json > trunc/toot-$N.json 2> trunc/toot-$N.log
  ./bin detect --weights trunc/out-$N/model.safetensors --seq $D/car-chaser-test --out trunc/det-$N.csv 2>/dev/null
  echo "$N $(./bin ap --detections trunc/det-$N.csv --seq $D/car-chaser-test --json)"
done
