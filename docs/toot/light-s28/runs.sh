#!/bin/bash
# Session 28's light-colour jitter: one bbox run per augmentation seed with
# `--light-jitter 0.2`, with the paper's crops and with `--no-crop`, on the
# seed-1 renders (the crops-only and whole-only rows are ../crops-s27/runs.sh).
# usage: runs.sh BIN DATA OUT   (DATA from `scenario --all --out DATA`)
set -e
BIN=$1; DATA=$2; OUT=$3
run() { # scenario name seed flags...
    local s=$1 n=$2 seed=$3; shift 3
    "$BIN" toot --train "$DATA/$s-train" --test "$DATA/$s-test" --strategy bbox \
        --runs 1 --seed "$seed" "$@" --out "$OUT/$s/$n-s$seed" --json > "$OUT/$s/$n-s$seed.json"
}
for seed in 1 2 3 4 5; do
    mkdir -p "$OUT/person-finder" "$OUT/car-chaser"
    run person-finder light "$seed" --light-jitter 0.2
    run person-finder whole-light "$seed" --no-crop --light-jitter 0.2
    run car-chaser light "$seed" --light-jitter 0.2
done
