#!/bin/bash
# Session 26: a held-out figure on the whole real validation set, and more of the real photos.
# The validation photos are in two halves (`prepare-real`: val-a, val-b). P8-a (shipped) trained
# on val-a and is held out on val-b only, the easier half. Its fold the other way round, P8-b
# (the same pass with val-b among the real photos), is held out on val-a; the two together
# score every validation photo with a model that never saw it (cross_fold.py pools their
# detections into one evaluation over `val/`): a two-fold estimate of the recipe on the whole set.
# P9-a/P9-b: the same two folds with real photos in half of every batch instead of a quarter
# (4 of 8; 1,058 steps instead of 705, so three times the real draws), the polish's rates.
# From P6-ol, one epoch, one thread each, two side by side.
# Rule fixed before the scores (revised before any score of these runs, when the unpadded
# evaluation moved P8-a's val-b figures below P6-ol's closed ones; see the card):
#   a recipe's real figure is its cross-fold estimate on val/ (P6-ol's: its own score on val/,
#   held out from it); the mean of the four real APs (standard and paper, both statuses) ranks
#   P6-ol, P8 (P8-a + P8-b) and P9 (P9-a + P9-b), among those whose fold-a model keeps the mean
#   of 08 and 09's four standard APs within a point of P6-ol's;
#   P8 first: P8-a stays shipped; P9 first: P9-a goes to choose_general.py ship on fresh-m (seed
#   20261233, rendered before these passes) against P8-a; P6-ol first: P6-ol goes back.
# (The runs started under this script's first form, P8-b beside P9-a, then P9-b once both had
# ended; it was reshaped while they ran, and run-p9b.sh started P9-b as soon as P8-b ended.)
cd /work/main
O=runs/p9
mkdir -p $O
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
S="datasets/sim-base/building_08 datasets/sim-base/building_09"
P6=runs/p8/P6-ol.pt
Q='"lr": 5e-5, "lr_backbone": 5e-5, "mixed_share": 0.25, "mixed_open_share": 0.5'
H='"lr": 5e-5, "lr_backbone": 5e-5, "mixed_share": 0.5, "mixed_open_share": 0.5'
lane() {  # name, recipe fields, held-out half, trained half
  ( time .venv/bin/doorqual train-general --init $P6 --dataset $B \
      --real datasets/real/train datasets/real/$4 --val datasets/real/$3 $S \
      --epochs 1 --recipe "{$2}" --out $O/$1.pt --seed 5 --threads 1 ) >> $O/$1.log 2>&1
}
# two lanes: P8-b then P9-b in one, P9-a (half as long again) in the other
( lane P8-b "$Q" val-a val-b; lane P9-b "$H" val-a val-b ) &
lane P9-a "$H" val-b val-a &
wait
touch $O/train.done
