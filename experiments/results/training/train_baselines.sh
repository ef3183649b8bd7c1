#!/usr/bin/env bash
# The baselines of this run, trained on DATA's train_ball_indoor_normal (seeded 720/80 split),
# 6 epochs, batch 16, Adam lr 0.001, seed 0, one torch thread each. Two of these loops ran side
# by side (one per core): ef-snn in one, ef-ann then est-ann in the other.
# Ours under the same policy starts from the motion pathway with its gains fitted on the 720
# training samples (--init motion --fit-gains 720); the shipped models/dodgenet*.pt are that
# start fitted on a 4,000-sample training set (models/dodgenet_training.md).
set -euo pipefail
DATA=${1:?data set folder}; MODELS=${2:?output folder}
for W in 30 50 100; do
  snnc train --scheme ours --data "$DATA" --window "$W" --init motion --fit-gains 720 --epochs 6 \
      --batch 16 --seed 0 --threads 1 -o "$MODELS/ours_w$W.pt"
done
for scheme in ef-snn ef-ann est-ann; do
  for W in 30 50 100; do
    snnc train --scheme "$scheme" --data "$DATA" --window "$W" --epochs 6 --batch 16 --seed 0 \
        --threads 1 -o "$MODELS/${scheme}_w$W.pt"
  done
done
