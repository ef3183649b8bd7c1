"""Size and load time of DodgeNet's build (schema 2) against the same tables stored as int64.

    .venv/bin/python benchmarks/bench_build_format.py [--runs N]

Compiles the shipped DodgeNet for Kapoho Bay (``models/dodgenet.yaml``) into a temporary
folder and prints the build's size and the time of :func:`snncompiler.artifact.load`
(hashes, schemas, dtype and index checks: the whole validated load; median of ``--runs``).
Baseline, in the same process: every table of that build written the way schema 1 wrote it
(one ``int64`` ``.npy`` per field, the raw CSR pointers and offsets, weights as mantissas,
both input routes and event map) and read back the way schema 1 read it (sha256 of each
file, then ``np.load``); schema 1's index checks, which schema 2 shares, are not in it, so
the load ratio flatters the baseline.
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import tempfile
import time
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np

from snncompiler.artifact import load
from snncompiler.pipeline import compile_recipe
from snncompiler.recipe import resolve_recipe

ROOT = Path(__file__).resolve().parents[1]


def tree_bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file())


def int64_arrays(value, prefix: str = "") -> dict[str, np.ndarray]:
    """Every array field of a (nested) dataclass, flattened by dotted name."""
    found: dict[str, np.ndarray] = {}
    items = (enumerate(value) if isinstance(value, tuple)
             else ((f.name, getattr(value, f.name)) for f in fields(value)))
    for name, item in items:
        if isinstance(item, np.ndarray):
            found[f"{prefix}{name}"] = np.asarray(item, np.int64)
        elif is_dataclass(item) or (isinstance(item, tuple) and item and is_dataclass(item[0])):
            found.update(int64_arrays(item, f"{prefix}{name}."))
    return found


def write_int64(folder: Path, build) -> None:
    """Schema 1's bytes: one int64 .npy per array (here one per core and field, where schema 1
    concatenated the cores: the same data, a few more headers)."""
    arrays = {**int64_arrays(build.tables, "tables."), **int64_arrays(build.qgraph, "qgraph.")}
    for name, array in arrays.items():
        np.save(folder / f"{name}.npy", array)


def read_int64(folder: Path) -> None:
    for path in sorted(folder.iterdir()):
        data = path.read_bytes()
        hashlib.sha256(data).hexdigest()
        np.load(path, allow_pickle=False)


def median_seconds(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        dest = Path(tmp) / "dodgenet"
        recipe = resolve_recipe(ROOT / "models" / "dodgenet.yaml", {"output": str(dest)})
        compile_recipe(recipe)
        build = load(dest)
        old = Path(tmp) / "int64"
        old.mkdir()
        write_int64(old, build)
        size, old_size = tree_bytes(dest), tree_bytes(old)
        t_load = median_seconds(lambda: load(dest), args.runs)
        t_old = median_seconds(lambda: read_int64(old), args.runs)
    print(f"DodgeNet on kapoho-bay, {sum(c.synapses.offset.size for c in build.tables.cores):,} synapses")
    print(f"  build size: schema 2 {size:,} bytes ({size / 2**20:.2f} MiB); the same tables "
          f"as int64 {old_size / 1e6:.2f} MB: {old_size / size:.1f}x smaller (goal <= 4 MB)")
    print(f"  load: schema 2 validated load {t_load * 1e3:.0f} ms; int64 files hashed + parsed "
          f"(no checks) {t_old * 1e3:.0f} ms: ratio {t_old / t_load:.2f}x (goal <= 200 ms)")


if __name__ == "__main__":
    main()
