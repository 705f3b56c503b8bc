#!/usr/bin/env bash
# Session 36's runs, from a folder holding 428267e's release binary as ./cb
# and the seed-1 renders under data/ (session 31). Each is one run, seed 1,
# AP every 50 train frames (25 on person-finder).
set -euo pipefail
run() { out=$1; shift; ./cb toot --runs 1 --seed 1 --json --out "$out" "$@" > "$out.json"; }

# 1. Car-chaser's test phase in other conditions (diagnostics: the renders
#    came from throwaway builds of scenario/recipe.rs, not in the code).
#    noon/: the same test phase (same town, route, frames and ground truth)
#    in the train phase's light: noon sun, shadow 0.6, no tint, exposure
#    1.0, the train phase's grass (CB_NOON in that build).
#    trainlike/: the test phase's town, route seed and target sizes
#    (9-110 px), everything else the train phase's: light, parked cars,
#    street and route trees, occluders, traffic, look-alikes, gusts,
#    clouds, noise and JPEG quality (CB_TRAINLIKE in that build; fewer
#    occluders change the route's plan, so its frames differ).
#    trainsize/: the test phase with the train phase's target sizes
#    (11-170 px: the drone flies lower), everything else the test
#    phase's (CB_TRAINSIZE; the same route plan, other altitudes).
#    sametown/: the test phase in the train phase's town (the world's
#    seed of the train phase, the test phase's style: evening light, more
#    parked cars and trees; CB_SAMETOWN in scenario/mod.rs).
#    Each: `scenario --name car-chaser --phase test --seed 1 --out DIR`
#    with the build's variable set. The built-in test phase's own runs are
#    session 35's cc-paper-s1 and cc-whole-s1 (the --replay-batch rule).
#    Figure: python3 ../transfer-s35/curves.py curves.png TITLE
#    target=0.422 LABEL=ROUNDS.CSV ... -- TITLE ...
run noon-cc --strategy bbox --train data/car-chaser-train --test noon/car-chaser-test --eval-every 50
run noon-rb-cc --strategy bbox --train data/car-chaser-train --test noon/car-chaser-test --eval-every 50 --replay 200 --replay-batch
run trainlike-cc --strategy bbox --train data/car-chaser-train --test trainlike/car-chaser-test --eval-every 50
run trainsize-cc --strategy bbox --train data/car-chaser-train --test trainsize/car-chaser-test --eval-every 50
run trainsize-rb-cc --strategy bbox --train data/car-chaser-train --test trainsize/car-chaser-test --eval-every 50 --replay 200 --replay-batch
run sametown-cc --strategy bbox --train data/car-chaser-train --test sametown/car-chaser-test --eval-every 50
run sametown-rb-cc --strategy bbox --train data/car-chaser-train --test sametown/car-chaser-test --eval-every 50 --replay 200 --replay-batch

# 2. The detector correcting the tracker while it tracks (throwaway builds
#    of the rule in correct.patch beside this script, on with
#    track+reacquire: a detection scoring >= 0.5 that overlaps the tracked
#    box at IoU >= 0.3 restarts the tracker on it). The corr* runs and
#    base-cc ran a first build that read the IoU from CB_CORRECT (off when
#    unset: base-cc is HEAD's track) and counted corrections as
#    re-acquisitions; the v* runs ran correct.patch with CB_CS / CB_CI
#    overriding its score and IoU.
run base-cc --strategy track --train data/car-chaser-train --test data/car-chaser-test --eval-every 50
CB_CORRECT=0.3 run corr-car-chaser --strategy track+reacquire --train data/car-chaser-train --test data/car-chaser-test --eval-every 50
CB_CORRECT=0.5 run corr5-cc --strategy track+reacquire --train data/car-chaser-train --test data/car-chaser-test --eval-every 50
CB_CORRECT=0.3 run corr-rb-cc --strategy track+reacquire --train data/car-chaser-train --test data/car-chaser-test --eval-every 50 --replay 200 --replay-batch
CB_CORRECT=0.3 run corr-person-finder --strategy track+reacquire --train data/person-finder-train --test data/person-finder-test --eval-every 50
CB_CS=0.7 run v73-pf --strategy track+reacquire --train data/person-finder-train --test data/person-finder-test --eval-every 25
CB_CI=0.5 run v55-pf --strategy track+reacquire --train data/person-finder-train --test data/person-finder-test --eval-every 25
CB_CORRECT=0.3 run corr-rb-pf --strategy track+reacquire --train data/person-finder-train --test data/person-finder-test --eval-every 25 --replay 200 --replay-batch

# 3. Car-chaser, five runs with the past in shuffled order (seeds 1-5).
./cb toot --train data/car-chaser-train --test data/car-chaser-test --strategy bbox --runs 5 --seed 1 --eval-every 50 --replay 200 --replay-batch --out cc-rb-r5 --json > cc-rb-r5.json
