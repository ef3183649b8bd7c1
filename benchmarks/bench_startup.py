"""Start-up time of the light commands, beside a bare Python start.

Prints the median wall time and CPU time of ``snnc --help``, ``snnc targets`` and ``snnc
inspect BUILD`` (each a fresh ``python -m snncompiler.cli`` process) and their ratios to
``python -c pass`` run the same way in the same session. Goals on this machine (issue 13): ``--help`` and
``targets`` within 0.5 s, ``inspect`` within 1 s.

Then the whole ``snnc compile models/dodgenet.py --target kapoho-bay -o DIR`` process (goal
2.5 s, issue 15) beside ``python -c "import torch"``, which a ``.py`` model cannot avoid: the
difference is what snnc adds to torch's start (its other imports and the compile itself).

BUILD is a build directory (default: compiled here from models/dodgenet.yaml into a
temporary folder; that compile is not timed).

Run: ``.venv/bin/python benchmarks/bench_startup.py [BUILD] [--repeat N]``
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOALS_S = {"--help": 0.5, "targets": 0.5, "inspect": 1.0, "compile": 2.5}


def run_seconds(args: list[str], repeat: int) -> tuple[float, float]:
    """Median wall time and median CPU time (user + system of the child) of running ``args``
    ``repeat`` times, output discarded. On a shared machine the wall time includes waiting
    for a core; the CPU time does not."""
    walls, cpus = [], []
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return statistics.median(walls), statistics.median(cpus)


def compile_dodgenet(folder: Path) -> Path:
    build = folder / "build"
    subprocess.run([sys.executable, "-m", "snncompiler.cli", "compile", "--config",
                    str(ROOT / "models" / "dodgenet.yaml"), "-o", str(build)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return build


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("build", nargs="?", type=Path, help="build directory to inspect")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        build = args.build or compile_dodgenet(Path(tmp))
        snnc = [sys.executable, "-m", "snncompiler.cli"]
        wall0, cpu0 = run_seconds([sys.executable, "-c", "pass"], args.repeat)
        print(f"{'command':<18}{'wall s':>8}{'ratio':>7}{'cpu s':>8}{'ratio':>7}{'goal s':>8}")
        print(f"{'python -c pass':<18}{wall0:>8.3f}{1.0:>7.2f}{cpu0:>8.3f}{1.0:>7.2f}")
        for name, extra in (("--help", ["--help"]), ("targets", ["targets"]),
                            ("inspect", ["inspect", str(build)])):
            wall, cpu = run_seconds(snnc + extra, args.repeat)
            print(f"{'snnc ' + name:<18}{wall:>8.3f}{wall / wall0:>7.2f}{cpu:>8.3f}"
                  f"{cpu / max(cpu0, 1e-3):>7.2f}{GOALS_S[name]:>8.1f}")
        torch_wall, torch_cpu = run_seconds([sys.executable, "-c", "import torch"], args.repeat)
        compile_args = ["compile", str(ROOT / "models" / "dodgenet.py"), "--target", "kapoho-bay",
                        "-o", str(Path(tmp) / "compiled")]
        wall, cpu = run_seconds(snnc + compile_args, args.repeat)
        print(f"{'import torch':<18}{torch_wall:>8.3f}{torch_wall / wall0:>7.2f}{torch_cpu:>8.3f}"
              f"{torch_cpu / max(cpu0, 1e-3):>7.2f}")
        print(f"{'snnc compile':<18}{wall:>8.3f}{wall / wall0:>7.2f}{cpu:>8.3f}"
              f"{cpu / max(cpu0, 1e-3):>7.2f}{GOALS_S['compile']:>8.1f}")
        print(f"snnc compile adds {wall - torch_wall:.3f} s wall ({cpu - torch_cpu:.3f} s CPU) "
              f"to importing torch ({wall / torch_wall:.2f}x)")


if __name__ == "__main__":
    main()
