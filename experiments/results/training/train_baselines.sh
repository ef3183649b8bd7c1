#!/usr/bin/env bash
# The baselines of this run, trained on DATA's train_ball_indoor_normal (seeded 720/80 split),
# 6 epochs, batch 16, Adam lr 0.001, seed 0, one torch thread each. Two of these loops ran side
# by side (one per core): ef-snn in one, ef-ann then est-ann in the other.
# Ours is not trained: it is the shipped motion pathway (models/dodgenet*.pt, written with
# `snnc train --init motion --epochs 0`; models/dodgenet_training.md).
set -euo pipefail
DATA=${1:?data set folder}; MODELS=${2:?output folder}
for scheme in ef-snn ef-ann est-ann; do
  for W in 30 50 100; do
    snnc train --scheme "$scheme" --data "$DATA" --window "$W" --epochs 6 --batch 16 --seed 0 \
        --threads 1 -o "$MODELS/${scheme}_w$W.pt"
  done
done
