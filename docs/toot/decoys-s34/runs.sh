#!/bin/bash
# Session 34's commands, in a folder holding the release binary as ./cb, the seed-1 renders under data/
# (clickbait-edge scenario --name S --phase P --seed 1 --out data/S-P) and session 33's other car-chaser route
# under data-x/cc-train-salt (docs/toot/fine600-s33; a throwaway build rendered it, the train recipe with salted seeds).
set -e
run() { ./cb toot --train $1 --test $2 --strategy bbox --runs 1 --seed $3 --eval-every $4 ${5:+--decoys $5} --out $6 --json > $6.json; }
for S in 1 2; do
  run data/car-chaser-train data/car-chaser-test $S 50 "" cc-base-s$S;  run data/car-chaser-train data/car-chaser-test $S 50 2 cc-d2-s$S
  run data/car-chaser-train data-x/cc-train-salt $S 50 "" salt-base-s$S; run data/car-chaser-train data-x/cc-train-salt $S 50 2 salt-d2-s$S
done
for S in 1 2 3; do
  run data/person-finder-train data/person-finder-test $S 25 "" pf-base-s$S; run data/person-finder-train data/person-finder-test $S 25 2 pf-d2-s$S
done
# The peak's false positives: docs/toot/errors-s32/truncated-run.sh gives the detections after N train frames (450 on
# the test phase; 850 scored on data-x/cc-train-salt), then (Pillow in a venv):
#   python crops.py data/car-chaser-test det-450.csv top-false-positives-test-peak.png 48
#   python colour.py det-450.csv
#   python nored.py det-450.csv nored-450.csv && ./cb ap --detections nored-450.csv --seq data/car-chaser-test --json
