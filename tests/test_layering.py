"""The package's architecture, checked: imports point down one stack, torch and matplotlib stay
where they belong, modules stay small, and the light commands start without either.

The stack (a module may import its own layer and the layers below it, never one above):

    errors, parallel, allocator,          generic; the allocator's settings; where the shipped
    shipped, safe_files                   targets and models are; file safety
    ir                                    the data between stages
    schema, target, quant, costs          the hardware model
    nn, events                            torch modules for training; event-camera input
    frontends, passes                     model files -> Graph; the compiler stages and checks
    recipe                                the options of every stage
    artifact                              the build directory (knows no pass and no report)
    report, export                        drawing and writing other formats
    sim                                   the simulators
    pipeline                              the stage order
    api                                   the Python API
    dodging, runtime                      the application: nothing below knows it exists
    commands, cli                         the command line
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "snncompiler"

LAYERS = (
    ("errors", "parallel", "allocator", "shipped", "safe_files"),
    ("ir",),
    ("schema", "target", "quant", "costs"),
    ("nn", "events"),
    ("frontends", "passes"),
    ("recipe",),
    ("artifact",),
    ("report", "export"),
    ("sim",),
    ("pipeline",),
    ("api",),
    ("dodging", "runtime"),
    ("commands", "cli"),
)
LEVEL = {name: level for level, names in enumerate(LAYERS) for name in names}
#: Where a module may import torch (or matplotlib) at its top level; elsewhere only inside the
#: function that needs it.
TORCH_HOMES = ("frontends", "nn", "dodging")
MATPLOTLIB_HOMES = ("report", "dodging")
MAX_LINES = 400


def _modules() -> list[tuple[str, Path]]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        out.append((".".join(parts[:-1] if parts[-1] == "__init__" else parts), path))
    return out


def _unit(module: str) -> str | None:
    """The layer unit of ``snncompiler.X...``: ``X`` (None for the package itself)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _imports(module: str, path: Path) -> list[tuple[str, int, bool]]:
    """``(imported module, line, at top level)`` of every import in a file."""
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            names = [f"{base}.{a.name}" if base == "snncompiler" else base for a in node.names]
        else:
            continue
        found += [(name, node.lineno, id(node) in top) for name in names]
    return found


def test_every_unit_has_a_layer():
    units = {_unit(module) for module, _ in _modules()} - {None}
    assert units <= set(LEVEL), f"put {sorted(units - set(LEVEL))} in LAYERS"


def test_imports_point_down_the_stack():
    problems = []
    for module, path in _modules():
        unit = _unit(module)
        if unit is None:
            continue
        for name, line, _ in _imports(module, path):
            other = _unit(name) if name.startswith("snncompiler.") else None
            if other in LEVEL and LEVEL[other] > LEVEL[unit]:
                problems.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {unit} (layer "
                                f"{LEVEL[unit]}) imports {name} (layer {LEVEL[other]})")
    assert not problems, "imports against the layering:\n" + "\n".join(problems)


@pytest.mark.parametrize("library, homes", [("torch", TORCH_HOMES), ("matplotlib", MATPLOTLIB_HOMES)])
def test_heavy_libraries_only_at_home(library, homes):
    problems = [f"{path.relative_to(PACKAGE.parent)}:{line}: imports {name} at module level"
                for module, path in _modules() if _unit(module) not in homes
                for name, line, top in _imports(module, path)
                if top and name.split(".")[0] == library]
    assert not problems, "\n".join(problems)


def test_no_module_over_the_line_budget():
    long = {str(path.relative_to(PACKAGE.parent)): n for _, path in _modules()
            if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_the_layering_check_catches_an_upward_import(tmp_path):
    """The walker itself: an artifact module importing the report, even lazily, is reported."""
    bad = tmp_path / "snncompiler" / "artifact" / "bad.py"
    bad.parent.mkdir(parents=True)
    bad.write_text("import numpy\n\ndef f():\n    from ..report.html import render_html\n")
    (name, line, top), = [i for i in _imports("snncompiler.artifact.bad", bad) if "snncompiler" in i[0]]
    assert (name, line, top) == ("snncompiler.report.html", 4, False)
    assert LEVEL[_unit(name)] > LEVEL["artifact"]


# --- light commands start without torch or matplotlib ---------------------------------------

PROBE = """
import json, sys
from snncompiler.cli import main
try:
    status = main(sys.argv[1:])
except SystemExit as exc:
    status = exc.code
print(json.dumps({"status": status, "loaded": sorted({m.split('.')[0] for m in sys.modules})}))
"""


def _probe(args: list[str], cwd: Path) -> dict:
    done = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def light_inputs(tmp_path_factory):
    """``snnc compile`` of a small 8x8 network, a spike raster for it and an event file."""
    from snncompiler.cli import main
    from snncompiler.events import EventStream, make_events, write_events_npz
    from test_simulate_verify_cli import MODEL

    folder = tmp_path_factory.mktemp("light")
    (folder / "small.py").write_text(MODEL)
    build = folder / "build"
    assert main(["compile", str(folder / "small.py"), "--target", "wolf-mountain", "-o", str(build),
                 "--steps", "20"]) == 0
    np.save(folder / "raster.npy", np.random.default_rng(0).integers(0, 2, (6, 1, 2 * 8 * 8)))
    rng = np.random.default_rng(1)
    t = np.sort(rng.integers(0, 200_000, 3000))
    events = make_events(t, rng.integers(0, 64, t.size), rng.integers(0, 48, t.size),
                         rng.integers(0, 2, t.size))
    write_events_npz(folder / "ev.npz", EventStream(events, 64, 48))
    return folder, build


@pytest.mark.slow
@pytest.mark.parametrize("command", [
    ["--help"], ["targets"], ["targets", "show", "kapoho-bay"], ["inspect", "{build}"],
    ["simulate", "{build}", "--input", "{folder}/raster.npy"], ["verify", "{build}", "--samples", "2"],
    ["events", "info", "{folder}/ev.npz"],
    ["kep", "{folder}/ev.npz", "-o", "{folder}/key.npz", "--size", "64x48"],
    ["run", "{build}", "--source", "{folder}/ev.npz", "--window-ms", "50", "--speed", "0"],
], ids=lambda c: " ".join(c[:2]))
def test_light_commands_import_neither_torch_nor_matplotlib(command, light_inputs):
    folder, build = light_inputs
    args = [word.format(build=build, folder=folder) for word in command]
    result = _probe(args, folder)
    assert result["status"] == 0, f"snnc {' '.join(args)} failed"
    heavy = sorted(set(result["loaded"]) & {"torch", "matplotlib"})
    assert heavy == [], f"snnc {' '.join(args)} imported {heavy}"


@pytest.mark.slow
def test_a_one_chip_compile_imports_only_what_it_uses(light_inputs, tmp_path):
    """``snnc compile`` of a model file onto one chip needs neither NIR's reader (nir, h5py)
    nor networkx (only placements over several chips use it): issue 15's start-up goal."""
    folder, _ = light_inputs
    result = _probe(["compile", str(folder / "small.py"), "--target", "kapoho-bay", "-o",
                     str(tmp_path / "build"), "--steps", "20"], folder)
    assert result["status"] == 0
    unused = sorted(set(result["loaded"]) & {"nir", "h5py", "networkx"})
    assert unused == [], f"a one-chip compile imported {unused}"
