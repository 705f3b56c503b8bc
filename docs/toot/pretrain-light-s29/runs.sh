#!/bin/bash
# Session 29: the detector pretrained with the light's colour in its jitter,
# then one bbox run per augmentation seed on the seed-1 renders, with the
# paper's online batch and with `--light-jitter 0.2` (the shipped weights'
# rows are ../crops-s27/runs.sh and ../light-s28/runs.sh).
# usage: runs.sh BIN DATA OUT   (DATA from `scenario --all --out DATA`)
set -e
BIN=$1; DATA=$2; OUT=$3
W=$OUT/pretrained/ssd-light.safetensors
"$BIN" pretrain detector --out "$OUT/pretrained/ckpt.safetensors" --steps 4000 --batch 8 \
    --lr 0.001 --scene-size 300 --seed 1 --light-jitter 0.2 --ship "$W"
run() { # scenario name seed flags...
    local s=$1 n=$2 seed=$3; shift 3
    mkdir -p "$OUT/$s"
    "$BIN" toot --train "$DATA/$s-train" --test "$DATA/$s-test" --strategy bbox --runs 1 \
        --seed "$seed" --weights "$W" "$@" --out "$OUT/$s/$n-s$seed" --json > "$OUT/$s/$n-s$seed.json"
}
for seed in 1 2 3 4 5; do
    run person-finder paper "$seed"
    run person-finder light "$seed" --light-jitter 0.2
done
for seed in 1 2 3; do
    run car-chaser paper "$seed"
done
