#!/bin/bash
# EF-ANN and EST-ANN at W = 30, 50, 100: the training policy of ours (6 epochs, batch 16, seed 0).
cd /work/wt/i11 && export PYTHONPATH=$PWD
for scheme in ef-ann est-ann; do for w in 30 50 100; do
  /usr/bin/time -f "%e s wall" nice -n 10 /work/main/.venv/bin/snnc train --scheme $scheme --data /work/data/i10_traindata \
    --window $w -o /work/data/i11/models/${scheme}_w$w.pt --epochs 6 --batch 16 --seed 0 --threads 1 \
    > /work/data/i11/logs/${scheme}_w$w.log 2>&1
done; done
