#!/bin/bash
# EST-ANN at W = 100, REDUCED budget (compute): 2 epochs (policy: 6; the spiking schemes got 2), batch 16, seed 0; starts when W = 50 is done.
while [ ! -f /work/data/i11/models/est-ann_w50.json ]; do sleep 20; done
cd /work/data/i11/code && export PYTHONPATH=$PWD
/usr/bin/time -f "%e s wall" nice -n 10 /work/main/.venv/bin/snnc train --scheme est-ann --data /work/data/crossing \
    --window 100 -o /work/data/i11/models/est-ann_w100.pt --epochs 2 --batch 16 --seed 0 --threads 1 \
    > /work/data/i11/logs/est-ann_w100.log 2>&1
