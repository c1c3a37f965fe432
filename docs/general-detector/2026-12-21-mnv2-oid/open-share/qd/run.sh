#!/bin/bash
# Session 22: a QD25 recipe for mnv2-oid within 5 min per 150 images on 2 cores (mnv2-oid-qd: 9.2).
# Chosen on building 09 (quarter 1, scored on quarter 4) among three at about 4.3 min per 150:
#   A  mnv2-oid-qd-20                                        (half the epochs)
#   B  mnv2-oid-qd-20:{"lr": 1e-4, "lr_backbone": 1e-5}      (half the epochs at twice the rates)
#   C  mnv2-oid-qd-30:{"frozen_stride": 32}                  (backbone frozen, 30 epochs)
# by the mean of the two standard APs; then the chosen one against mnv2-oid-qd on fresh-h
# building 00 (no QD choice looked at it). Rule fixed here: it becomes mnv2-oid's qualified recipe
# if on fresh-h its mean standard AP is within 2 points of mnv2-oid-qd's.
cd /work/main
P=.venv/bin/python
$P -m bench.qd_recipe --dataset datasets/sim-base/building_09 --recipes mnv2-oid-qd-20 \
    'mnv2-oid-qd-20:{"lr": 1e-4, "lr_backbone": 1e-5}' 'mnv2-oid-qd-30:{"frozen_stride": 32}' \
    --threads 2 --json runs/qd/b09.json > runs/qd/b09.log 2>&1
chosen=$($P - <<'PY'
import json
rows = {k: v for k, v in json.load(open("runs/qd/b09.json")).items() if k != "GD"}
print(max(rows, key=lambda k: sum(rows[k]["ap"]["standard"].values()) / 2))
PY
)
echo "chosen on 09: $chosen" > runs/qd/chosen.log
$P -m bench.qd_recipe --dataset datasets/fresh-h/building_00 --recipes mnv2-oid-qd "$chosen" \
    --threads 2 --json runs/qd/fresh-h00.json > runs/qd/fresh-h00.log 2>&1
