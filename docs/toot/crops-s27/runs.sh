#!/bin/bash
# Session 27's crop comparison: one bbox run per augmentation seed, with the
# paper's cropped duplicates, with `--no-crop`, and with `--no-crop --replay
# 200`, on the seed-1 renders.
# usage: runs.sh BIN DATA OUT   (DATA from `scenario --all --out DATA`)
set -e
BIN=$1; DATA=$2; OUT=$3
mkdir -p "$OUT"
run() { # scenario name seed flags...
    local s=$1 n=$2 seed=$3; shift 3
    "$BIN" toot --train "$DATA/$s-train" --test "$DATA/$s-test" --strategy bbox \
        --runs 1 --seed "$seed" "$@" --out "$OUT/$s/$n-s$seed" --json > "$OUT/$s/$n-s$seed.json"
}
for s in person-finder car-chaser; do
    mkdir -p "$OUT/$s"
    seeds="1 2 3 4 5"
    for seed in $seeds; do
        run "$s" cropped "$seed"
        run "$s" whole "$seed" --no-crop
        run "$s" whole-replay "$seed" --no-crop --replay 200
    done
done
