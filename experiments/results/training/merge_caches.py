"""Join `evaluations.json` caches of `run_part.py` runs into OUT (a key in two caches must hold
the same record: a part started from a copy of another's cache).

    python merge_caches.py OUT OUT_A OUT_B
"""

import json
import sys
from pathlib import Path

out, parts = Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]]
merged: dict = {}
for part in parts:
    cache = json.loads((part / "evaluations.json").read_text())
    clash = {key for key in merged.keys() & cache.keys() if merged[key] != cache[key]}
    if clash:
        raise SystemExit(f"{part}: evaluations that differ from those merged: {sorted(clash)}")
    merged |= cache
out.mkdir(parents=True, exist_ok=True)
(out / "evaluations.json").write_text(json.dumps(merged, indent=1, sort_keys=True) + "\n")
print(f"{len(merged)} evaluations -> {out / 'evaluations.json'}")
