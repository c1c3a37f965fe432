#!/bin/bash
# Session 19: after T9.sh, the ninth pass's base chosen by the rule below (fixed before any score of
# T9 / T9-open was seen), then pass ten from it beside its twin with fewer real photos in a batch
# (mixed_share 0.25: 2 of 8; renders' open doors are where mnv2-oid lags small); one thread each;
# then both scored on the selection sets; the candidate chosen by the same rule goes, with small,
# to the fresh buildings fresh-f (seed 20261225), which no choice looked at.
cd /work/main
P=.venv/bin/python
while pgrep -f "runs/mnv2/T9.sh" >/dev/null; do sleep 20; done
# The rule (docs/experiments/choose_general.py choose, which now owns it; on these scores it
# chooses as the inline copy that ran did): among those ahead of small on the real photos in both
# modes and both statuses, the highest mean of the six standard APs (real, 08, 09).
choose() { $P docs/experiments/choose_general.py choose "$@"; }
base=$(choose runs/mnv2/scores-T9.jsonl)
echo "pass nine chosen: $base" > runs/mnv2/chosen-s19.txt
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
if [ "$base" = runs/mnv2/T9-open.pt ]; then X=', "mixed_open_share": 0.4'; else X=''; fi
R="{\"lr\": 1e-4, \"lr_backbone\": 1e-5, \"warmup_steps\": 50$X}"
R25="{\"lr\": 1e-4, \"lr_backbone\": 1e-5, \"warmup_steps\": 50, \"mixed_share\": 0.25$X}"
echo "recipes: $R / $R25" >> runs/mnv2/chosen-s19.txt
( time .venv/bin/doorqual train-general --init $base --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe "$R" --out runs/mnv2/T10.pt --seed 8 --threads 1 ) > runs/mnv2/T10.log 2>&1 &
( time .venv/bin/doorqual train-general --init $base --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe "$R25" --out runs/mnv2/T10-r25.pt --seed 8 --threads 1 ) > runs/mnv2/T10-r25.log 2>&1 &
wait
$P docs/experiments/score_general.py runs/mnv2/T10.pt runs/mnv2/T10-r25.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 --threads 2 \
    --out runs/mnv2/scores-T10.jsonl > runs/mnv2/scores-T10.log 2>&1
best=$(choose runs/mnv2/scores-T9.jsonl runs/mnv2/scores-T10.jsonl)
echo "to fresh-f: $best" >> runs/mnv2/chosen-s19.txt
FRESH="fresh-f00=datasets/fresh-f/building_00 fresh-f01=datasets/fresh-f/building_01 fresh-f02=datasets/fresh-f/building_02"
$P docs/experiments/score_general.py $best models/weights/general-small.pt --set $FRESH --threads 2 \
    --out runs/mnv2/scores-fresh-f.jsonl > runs/mnv2/scores-fresh-f.log 2>&1
