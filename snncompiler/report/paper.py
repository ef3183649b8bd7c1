"""The paper's published figures that our tables and plots set beside our own, in one place.

Quoted from the paper (DESIGN.md section 5; Fig. 6 and Tables 4-6); nothing here is measured.
"""

from __future__ import annotations

#: (scheme, set, window) -> the paper's success rate (Fig. 6 and Table 4; window None: any).
SUCCESS = {("ours", "ball_indoor_normal", 30): 0.9725,
           ("ours", "ball_indoor_normal", 50): 0.98,
           ("ours", "ball_indoor_normal", 100): 0.98,
           ("ef-snn", "ball_indoor_low", None): 0.8975}
#: The paper's Table 4 range for ours over the eight sets.
OURS_RANGE = (0.9725, 0.9825)
#: object -> (events per sample, after KEP, kept fraction) in the paper's Table 5 and text.
KEP = {"ball": (1765, 529, 0.299), "human": (3345, 585, 0.1749)}
#: Most success the paper loses to KEP on any set (Table 5).
KEP_MAX_LOSS = 0.0075
#: The paper's Table 6: (scheme, platform) -> (inferences/s, mJ per inference).
TABLE6 = {("ours", "Kapoho Bay"): (122, 1.39), ("ef-snn", "Kapoho Bay"): (2, 85.0),
          ("ef-ann", "RTX 4090"): (1179, 36.47), ("est-ann", "RTX 4090"): (286, 150.35),
          ("ef-ann", "Jetson Orin NX 25 W"): (369, 10.76),
          ("est-ann", "Jetson Orin NX 25 W"): (83, 50.08),
          ("ef-ann", "Jetson Orin NX 10 W"): (244, 6.68),
          ("est-ann", "Jetson Orin NX 10 W"): (59, 32.31)}
