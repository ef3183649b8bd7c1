"""Recipes: strict validation naming file and key, paths relative to the recipe, flags win."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from snncompiler.errors import ConfigError, TargetError
from snncompiler.frontends.architecture import TimeSpec
from snncompiler.recipe import TimeOptions, resolve_recipe
from snncompiler.target import load_target

REPO = Path(__file__).resolve().parents[1]


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sub" / "recipe.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_shipped_dodgenet_recipe_resolves_to_existing_files():
    recipe = resolve_recipe(REPO / "models" / "dodgenet.yaml", {})
    assert recipe.model is None and len(recipe.network.layers) == 15   # declared as data
    assert recipe.weights_path.resolve() == (REPO / "models" / "dodgenet.pt").resolve()
    assert load_target(recipe.target).name == "kapoho-bay"
    assert recipe.output_path.resolve() == (REPO / "build" / "dodgenet-kapoho-bay").resolve()
    assert recipe.time.drain_steps_for(7) == 7


def test_paths_are_relative_to_the_recipe_file(tmp_path):
    path = _write(tmp_path, "model: net.pt\nweights: w/net.pt\ntarget: ../boards/x.yaml\n"
                            "output: out\n")
    recipe = resolve_recipe(path, {})
    folder = tmp_path / "sub"
    assert Path(recipe.model) == folder / "net.pt"
    assert Path(recipe.weights) == folder / "w" / "net.pt"
    assert Path(recipe.target) == tmp_path / "boards" / "x.yaml"
    assert Path(recipe.output) == folder / "out"


def test_target_name_is_not_treated_as_a_path(tmp_path):
    recipe = resolve_recipe(_write(tmp_path, "model: m.pt\ntarget: wolf-mountain\noutput: o\n"), {})
    assert recipe.target == "wolf-mountain"


def test_typo_is_a_config_error_naming_file_and_key(tmp_path):
    path = _write(tmp_path, "model: m.pt\ntarget: kapoho-bay\noutput: o\n"
                            "partition:\n  share_cors: false\n")
    with pytest.raises(ConfigError, match=r"recipe .*recipe\.yaml[\s\S]*partition\.share_cors: unknown key"):
        resolve_recipe(path, {})


def test_every_problem_is_reported_at_once(tmp_path):
    path = _write(tmp_path, "weights: w.pt\ntime:\n  steps: 0\n  drain: 3\n")
    with pytest.raises(ConfigError) as info:
        resolve_recipe(path, {})
    keys = sorted(p.split(":")[0] for p in info.value.problems)
    assert keys == ["model", "target", "time.drain", "time.steps"]


def test_wrong_type_is_refused_not_coerced(tmp_path):
    path = _write(tmp_path, "model: m.pt\ntarget: kapoho-bay\noutput: o\ntime:\n  steps: '30'\n")
    with pytest.raises(ConfigError, match=r"time\.steps: .*'30'"):
        resolve_recipe(path, {})


def test_flags_override_the_recipe(tmp_path):
    path = _write(tmp_path, "model: m.pt\ntarget: kapoho-bay\noutput: o\ntime:\n  steps: 30\n")
    recipe = resolve_recipe(path, {"target": "wolf-mountain", "output": "elsewhere",
                                   "time.steps": 100, "partition.tolerance": 0.1,
                                   "quantization.weight_exponent": None})
    assert recipe.target == "wolf-mountain"
    assert recipe.output == "elsewhere"  # a flag's path stays relative to the working directory
    assert recipe.time.steps == 100
    assert recipe.partition.tolerance == 0.1
    assert recipe.quantization.weight_exponent == 0  # None means the flag was not given
    assert Path(recipe.model) == tmp_path / "sub" / "m.pt"


def test_flags_alone_make_a_recipe_and_missing_keys_are_named():
    recipe = resolve_recipe(None, {"model": "m.pt", "target": "kapoho-bay", "output": "b"})
    # steps left open: resolved from the model when it is loaded
    assert recipe.to_manifest()["time"] == {"steps": None, "drain_steps": None, "step_us": 1000}
    assert resolve_recipe(None, {"model": "m.pt", "target": "kapoho-bay"}).output is None
    with pytest.raises(ConfigError, match=r"target: missing key \(set it in the recipe or with its flag\)"):
        resolve_recipe(None, {"model": "m.pt"})


def test_bad_flag_value_says_it_came_from_the_command_line(tmp_path):
    path = _write(tmp_path, "model: m.pt\ntarget: kapoho-bay\noutput: o\n")
    with pytest.raises(ConfigError, match=r"time\.steps: .*\(from the command line\)"):
        resolve_recipe(path, {"time.steps": -1})


def test_unreadable_and_non_mapping_recipes(tmp_path):
    with pytest.raises(ConfigError, match=r"recipe .*absent\.yaml does not exist"):
        resolve_recipe(tmp_path / "absent.yaml", {})
    with pytest.raises(ConfigError, match="must hold a mapping"):
        resolve_recipe(_write(tmp_path, "- a\n- b\n"), {})


def test_targets_still_report_their_own_problems(tmp_path):
    (tmp_path / "chip.yaml").write_text((REPO / "targets" / "loihi1.yaml").read_text())
    bad = tmp_path / "board.yaml"
    bad.write_text("name: b\nchip: chip.yaml\nn_chips: 1\nchip_grid: [1, 1]\nextra: 1\n")
    with pytest.raises(TargetError, match=r"board\.yaml[\s\S]*extra: unknown key \(check its "
                                          r"spelling against targets/loihi1\.yaml\)"):
        load_target(bad)


def test_a_model_on_the_command_line_replaces_the_declared_network():
    recipe = resolve_recipe(REPO / "models" / "dodgenet.yaml", {"model": "other.pt"})
    assert recipe.model == "other.pt" and recipe.network is None


@pytest.mark.parametrize("text, says", [
    ("target: kapoho-bay\n", "model: Value error, give the network as a model file"),
    ("model: m.pt\ntarget: kapoho-bay\nnetwork:\n  version: 1\n  input_shape: [4]\n  time: null\n"
     "  layers: [{name: a, type: flatten}]\n", "not both"),
    ("target: kapoho-bay\nnetwork:\n  version: 1\n  input_shape: [4]\n  time: null\n"
     "  layers: [{name: a, type: flatten}, {name: a, type: flatten}]\n", "two layers are named 'a'"),
    ("target: kapoho-bay\nnetwork:\n  version: 1\n  input_shape: [4]\n  time: null\n"
     "  layers: [{name: a, type: dense, units: 3}]\n", "network.layers.0: Input tag 'dense'"),
])
def test_the_network_is_one_model_file_or_one_valid_declaration(tmp_path, text, says):
    with pytest.raises(ConfigError, match=re.escape(says)):
        resolve_recipe(_write(tmp_path, text), {})


def test_open_steps_take_the_model_window_else_30():
    assert TimeOptions().with_model_window(None).steps == 30
    assert TimeOptions().with_model_window(TimeSpec(steps=100, step_us=1000)).steps == 100
    assert TimeOptions(steps=50).with_model_window(TimeSpec(steps=100, step_us=1000)).steps == 50
