"""The Python API (snncompiler.compile / load): the README's example runs as written, and
``import snncompiler`` stays light."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python API"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.slow
def test_the_readme_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(readme_example(), "README.md (Python API)", "exec"), namespace)
    build, saved, run = namespace["build"], namespace["saved"], namespace["run"]
    assert build.path is None and saved.path == Path("build/small-wolf-mountain")
    assert (tmp_path / "build" / "small-wolf-mountain" / "manifest.json").is_file()
    assert run.output_counts().shape == (2, 3) and run.output_counts().sum() > 0
    report = namespace["report"]
    assert report["reference_vs_quantized"]["identical"]
    assert report["reference_vs_chip_equivalent"]["identical"]   # exact: DESIGN section 4
    assert "cores used: 1" in capsys.readouterr().out
    for a, b in zip(build.tables.cores, saved.tables.cores):     # in memory == written
        assert np.array_equal(a.synapses.weight, b.synapses.weight)


def test_importing_the_package_loads_neither_torch_nor_the_compiler():
    probe = ("import json, sys, snncompiler; snncompiler.__version__; "
             "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
             "('torch', 'matplotlib') or m.startswith('snncompiler.'))))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert json.loads(done.stdout) == []


def test_unknown_attributes_are_still_errors():
    import snncompiler
    with pytest.raises(AttributeError, match="no attribute 'compiel'"):
        snncompiler.compiel  # noqa: B018
    assert {"compile", "load", "Compiled"} <= set(dir(snncompiler))
