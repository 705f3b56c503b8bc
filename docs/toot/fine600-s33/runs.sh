#!/bin/bash
# Session 33's commands for ssd-light-fine-600, in a folder holding the release binary as ./cb and the
# seed-1 renders under data/ (clickbait-edge scenario --name S --phase P --seed 1 --out data/S-P).
set -e
# Weights: LightFine's shipped tensors (all 113 fit), then 600 steps on 600 px scenes (33 min here; 100 steps for the first probe).
./cb pretrain detector --model ssd-light-fine-600 --init models/ssd-light-fine.safetensors --steps 600 \
  --scene-size 600 --seed 3 --checkpoint-every 50 --out w1/ckpt.safetensors --ship w1/fine600.safetensors
# P_0 and the bbox run (AP every 50 train frames; 15 min 05 s alone, 884 MB peak RSS).
./cb detect --seq data/car-chaser-test --weights w1/fine600.safetensors --out p0-cc.csv
./cb ap --detections p0-cc.csv --seq data/car-chaser-test --json
./cb toot --train data/car-chaser-train --test data/car-chaser-test --strategy bbox --runs 1 --seed 1 \
  --eval-every 50 --weights w1/fine600.safetensors --out bbox-600 --json
# The peak's weights: the same run on the first 600 train frames (docs/toot/errors-s32/truncated-run.sh with
# --weights w1/fine600.safetensors), then detect + ap, and the breakdown by target size:
python3 ../errors-s32/diag.py trunc/det-600.csv p0-cc.csv   # errors-at-p0-and-peak.txt
# Cost, one after the other, nothing else running:
./cb bench --model ssd-light-fine-600 --iters 5 --json; ./cb bench --model ssd-light-fine --iters 5 --json
