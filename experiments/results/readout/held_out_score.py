"""Float success of DodgeNet checkpoints on training windows 1600-2399 (a tie is wrong).

    python held_out_score.py TRAIN4K A.pt W [B.pt W ...]
"""

import sys

import numpy as np
import torch

from snncompiler.dodging.dataset import TRAIN_SET, load_set
from snncompiler.dodging.schemes import load_model
from snncompiler.dodging.train import accuracy, output_counts

HELD_OUT = np.arange(1600, 2400)

torch.set_num_threads(1)
every = load_set(sys.argv[1], TRAIN_SET)
for path, window in zip(sys.argv[2::2], sys.argv[3::2]):
    counts = output_counts(load_model("ours", path), every, int(window), indices=HELD_OUT)
    ties = float((counts[:, 0] == counts[:, 1]).mean())
    print(path, window, accuracy(counts, every.labels[HELD_OUT]), f"ties {ties:.4f}", flush=True)
