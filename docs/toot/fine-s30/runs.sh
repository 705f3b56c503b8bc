#!/bin/bash
# Session 30: the finer map (`ssd-light-fine`) on today's renders, against the
# same further pretraining of `ssd-light` (the control) and the shipped weights.
# Run in a scratch folder holding a release build as ./cb, REPO the checkout.
set -e
REPO=${REPO:?set REPO to the checkout}
./cb scenario --all --out data --seed 1
./cb pretrain detector --model ssd-light-fine --steps 2000 --batch 8 --lr 0.001 --scene-size 300 --seed 1 \
  --init $REPO/models/ssd-light.safetensors --out fine.safetensors
./cb pretrain detector --model ssd-light --steps 2000 --batch 8 --lr 0.001 --scene-size 300 --seed 1 \
  --init $REPO/models/ssd-light.safetensors --out light2k.safetensors
# One bbox run per augmentation seed (two side by side on the 2-core host).
run() { # WEIGHTS NAME SCENARIO SEED
  ./cb toot --train data/$3-train --test data/$3-test --strategy bbox --runs 1 --seed $4 \
    --weights $1 --out out/$2-$3-s$4 --json > out/$2-$3-s$4.json
}
mkdir -p out
for s in 1 2 3 4 5; do run fine.safetensors fine person-finder $s; run light2k.safetensors light2k person-finder $s; done
for s in 1 2 3; do run fine.safetensors fine car-chaser $s; done
