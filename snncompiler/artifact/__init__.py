"""The build directory: write it deterministically and atomically, load it only once verified.

FORMAT (schema version :data:`~snncompiler.artifact.format.SCHEMA_VERSION`)
---------------------------------------------------------------------------
Every JSON file has a strict pydantic model in :mod:`snncompiler.artifact.format` (unknown keys
refused); arrays are ``.npy`` (format 1.0, little-endian, C order, never pickled), each in the
narrowest integer type holding its values, declared in the manifest and checked on load
(:mod:`snncompiler.artifact.dtypes`)::

    manifest.json        Manifest: format name, schema_version, compiler_version, target name
                         and sha256/size of its YAML files, sha256/size of the model input
                         files, the resolved recipe, and sha256/size of every file below
    target.json          the resolved Target (every hardware number the build was made for)
    qgraph.json          QGraphDoc: the quantized network, layer by layer
    qgraph/layerNNN_weight.npy     weight fields W / weight_step of layer NNN
    qgraph/layerNNN_bias_mant.npy  per-neuron bias mantissas (layers with a bias)
    qgraph/layerNNN_delay.npy      per-synapse delays in steps (layers with delays)
    placement.json       PlacementDoc: each layer piece -> chip, core, compartment range;
                         per core used/limit of every resource; per layer cores, tiles and the
                         binding constraint; cores used and the lower bound
    tables.json          TablesDoc: layers, input, shifts, and every core's entry counts
    cores/<table>_<field>.npy      per-core tables, concatenated over cores in (chip, core)
                         order (see snncompiler.artifact.tables_io): compartments_* (layer,
                         neuron, profile, bias; profile_* registers; threshold_vth_mant),
                         synapses_* (CSR ptr, offset runs, weight fields, delays when
                         some is not 0; per list wgt_exp, storage, delay_bits, words),
                         input_axons_{list,base}, output_axons_{ptr,chip,core,axon}
                         (compartment -> destination chip, core, input axon)
    addresses/{chip,core,compartment}.npy   neuron address table: (layer, neuron) ->
                         (chip, core, compartment), layers concatenated in order
    input_routes/{ptr,chip,core,axon}.npy   flat input neuron -> (chip, core, axon)
    event_map/{offsets,chip,core,axon}.npy  input address A (paper Eq. 3) -> (chip, core,
                         axon), CSR; present when the input is (2, H, W)
    report.html          the placement report (heat map, tables); self-contained

Same inputs give byte-identical files: JSON has sorted keys and fixed indentation, arrays have
fixed headers, nothing holds a time stamp or an absolute path the recipe did not give.
:func:`write_build` fills a hidden temporary folder beside the destination and renames it
into place when complete; an existing build there is replaced only then, and a folder that is
not a build is never replaced. :func:`load` refuses (:class:`~snncompiler.errors.ArtifactError`,
naming the file and what is wrong) a build of another schema version (an older one with a
message to recompile it), with a missing, truncated, changed or unlisted file, an array in
another type than the manifest declares, or an index out of the target's range.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from snncompiler import __version__
from snncompiler.artifact.placement_doc import placement_problems
from snncompiler.artifact.format import SCHEMA_VERSION, FileEntry, Manifest, PlacementDoc, TargetRecord
from snncompiler.artifact.io import (
    MANIFEST_NAME, DirectoryReader, DirectoryWriter, check_destination, encode_json, fingerprint,
    parse_json, write_atomically)
from snncompiler.artifact.qgraph_io import read_qgraph, write_qgraph
from snncompiler.artifact.tables_io import read_tables, write_tables
from snncompiler.errors import ArtifactError, ConfigError, TargetError
from snncompiler.ir.qgraph import QuantizedGraph
from snncompiler.recipe import Recipe
from snncompiler.safe_files import read_input_bytes, write_file_atomically
from snncompiler.schema import read_yaml_mapping
from snncompiler.ir.tables import Tables
from snncompiler.passes.table_checks import qgraph_register_problems, register_problems, table_problems
from snncompiler.target import Target, resolve_target_path

TARGET_NAME = "target.json"
PLACEMENT_NAME = "placement.json"
REPORT_NAME = "report.html"
#: Largest manifest read (bytes): it lists files, it holds none.
MAX_MANIFEST_BYTES = 1 << 24


@dataclass(frozen=True, eq=False)
class Build:
    """A verified build directory, loaded."""

    path: Path
    manifest: Manifest
    target: Target
    qgraph: QuantizedGraph
    placement: PlacementDoc
    tables: Tables


def target_files(name_or_path: str | Path) -> dict[str, FileEntry]:
    """sha256 and size of a target's YAML files (the board file and its chip file), by name."""
    board = resolve_target_path(name_or_path)
    files = {board.name: fingerprint(board)}
    chip_ref = read_yaml_mapping(board, TargetError, "target file").get("chip")
    if isinstance(chip_ref, str) and (board.parent / chip_ref).is_file():
        files[Path(chip_ref).name] = fingerprint(board.parent / chip_ref)
    return dict(sorted(files.items()))


def input_files(recipe: Recipe) -> dict[str, FileEntry]:
    """sha256 and size of the model files a recipe names, by the path it gives."""
    paths = [path for path in (recipe.model, recipe.weights) if path is not None]
    missing = [path for path in paths if not Path(path).is_file()]
    if missing:
        raise ConfigError("the recipe names model files that do not exist",
                          [f"{path}: no such file" for path in missing])
    return {path: fingerprint(Path(path)) for path in paths}


def write_build(dest: str | Path, *, recipe: Recipe, target: Target, qgraph: QuantizedGraph,
                placement: PlacementDoc, tables: Tables, report_html: str) -> Path:
    """Write the build directory ``dest`` (see FORMAT) atomically; returns its path.

    ``report_html`` is the placement report page, rendered by the caller
    (:func:`snncompiler.report.html.render_html`): this module writes files, it draws nothing.

    Raises
    ------
    ArtifactError
        When ``dest`` exists and is not a build directory or an empty folder.
    ConfigError
        When a model file the recipe names has gone.
    """
    inputs = input_files(recipe)
    record = TargetRecord(name=target.name, files=target_files(recipe.target))
    weight_step = target.chip.registers.weight_mixed_sign.step

    def fill(writer: DirectoryWriter) -> None:
        writer.write_json(TARGET_NAME, target)
        write_qgraph(writer, qgraph, weight_step)
        writer.write_json(PLACEMENT_NAME, placement)
        write_tables(writer, tables, weight_step)
        writer.write_bytes(REPORT_NAME, report_html.encode())
        manifest = Manifest(schema_version=SCHEMA_VERSION, compiler_version=__version__,
                            target=record, inputs=inputs,
                            # Where the build goes is not what it is: the output is not recorded.
                            recipe=recipe.model_copy(update={"output": None}),
                            files=dict(sorted(writer.entries.items())),
                            arrays=dict(sorted(writer.dtypes.items())))
        writer.write_json(MANIFEST_NAME, manifest)

    return write_atomically(Path(dest), fill)


def _read_manifest(root: Path) -> Manifest:
    path = root / MANIFEST_NAME
    if not root.is_dir():
        raise ArtifactError(f"build directory {root} does not exist", ["run snnc compile first"])
    if not os.path.lexists(path):
        raise ArtifactError(f"{root} is not a build directory: it has no {MANIFEST_NAME}",
                            ["give the folder snnc compile -o wrote"])
    data = read_input_bytes(path, "build manifest", ArtifactError, single_link=True,
                            max_bytes=MAX_MANIFEST_BYTES)
    try:
        version = json.loads(data).get("schema_version") if data.strip().startswith(b"{") else None
    except (ValueError, RecursionError):
        raise ArtifactError(f"{path} is not valid JSON (truncated, or nested too deeply)",
                            ["rebuild it with snnc compile"]) from None
    if isinstance(version, int) and version < SCHEMA_VERSION:
        raise ArtifactError(f"{path}: schema version {version} is an older build format (int64 "
                            f"arrays); this snnc {__version__} reads version {SCHEMA_VERSION}",
                            [f"recompile it: snnc compile ... -o {root}"])
    if version != SCHEMA_VERSION:
        found = "no schema_version" if version is None else f"schema version {version!r}"
        raise ArtifactError(f"{path}: {found}, this snnc {__version__} reads "
                            f"version {SCHEMA_VERSION}", ["rebuild it with this snnc compile"])
    return parse_json(path, Manifest, max_bytes=MAX_MANIFEST_BYTES)


def _record_problems(manifest: Manifest, target: Target, tables: Tables) -> list[str]:
    """The manifest, target.json and tables.json must name one target."""
    names = {"manifest.json target.name": manifest.target.name, "target.json name": target.name,
             "tables.json target_name": tables.target_name}
    if len(set(names.values())) == 1:
        return []
    return ["the target names disagree: " + ", ".join(f"{k} {v!r}" for k, v in names.items())]


def load(path: str | Path) -> Build:
    """Load and verify a build directory (see FORMAT): hashes first, then schemas and ranges."""
    root = Path(path)
    manifest = _read_manifest(root)
    reader = DirectoryReader(root, manifest.files, manifest.arrays)
    reader.verify()
    target = reader.read_json(TARGET_NAME, Target)
    weight_step = target.chip.registers.weight_mixed_sign.step
    qgraph = read_qgraph(reader, weight_step)
    placement = reader.read_json(PLACEMENT_NAME, PlacementDoc)
    tables = read_tables(reader, weight_step)
    problems = (_record_problems(manifest, target, tables)
                or table_problems(tables, target) + register_problems(tables, target)
                + qgraph_register_problems(qgraph, target)
                or placement_problems(placement, tables))
    if problems:
        raise ArtifactError(f"build {root} fails its index checks against {target.name}", problems)
    return Build(path=root, manifest=manifest, target=target, qgraph=qgraph,
                 placement=placement, tables=tables)


def failure_report_dir(output: str | Path) -> Path:
    """Where a failed compile to ``output`` writes its placement report: ``OUTPUT.failed``
    beside it (never inside the build directory, which is all or nothing)."""
    output = Path(output)
    return output.parent / f"{output.name}.failed"


def write_failure_report(dir_or_path: str | Path, placement: PlacementDoc, report_html: str) -> Path:
    """Write ``placement.json`` and ``report.html`` of a failed placement into a folder.

    Parameters
    ----------
    dir_or_path
        The folder (made if needed; see :func:`failure_report_dir`).
    placement
        What was tried, with ``status="failed"`` and the error message
        (:func:`snncompiler.artifact.placement_doc.placement_doc` with ``error=...``).
    report_html
        The page :func:`snncompiler.report.html.render_html` drew of ``placement``.

    Returns
    -------
    Path
        The ``report.html`` written, for the error message to name.
    """
    folder = Path(dir_or_path)
    for name, data in ((PLACEMENT_NAME, encode_json(placement)),
                       (REPORT_NAME, report_html.encode())):
        write_file_atomically(folder / name, "the placement report", lambda handle: handle.write(data))
    return folder / REPORT_NAME


def load_placement_report(path: str | Path) -> PlacementDoc:
    """The placement document of a failure report folder (see :func:`write_failure_report`)."""
    return parse_json(Path(path) / PLACEMENT_NAME, PlacementDoc)
