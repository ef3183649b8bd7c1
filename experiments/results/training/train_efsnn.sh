#!/bin/bash
# EF-SNN at W = 30, 50, 100, REDUCED budget (compute): 2 epochs (ours policy: 6) on the 720/80 split, batch 16, seed 0.
cd /work/data/i11/code && export PYTHONPATH=$PWD
for w in 30 50 100; do
  /usr/bin/time -f "%e s wall" nice -n 10 /work/main/.venv/bin/snnc train --scheme ef-snn --data /work/data/i10_traindata \
    --window $w -o /work/data/i11/models/ef-snn_w$w.pt --epochs 2 --batch 16 --seed 0 --threads 1 \
    > /work/data/i11/logs/ef-snn_w$w.log 2>&1
done
