"""The dodging evaluation glue: events -> KEP -> event map -> reference simulator -> success."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from snncompiler.cli import main
from snncompiler.dodging.dataset import synthesize_set, window_spikes
from snncompiler.dodging.evaluate import compile_dodgenet, evaluate_set, window_addresses, window_set
from snncompiler.sim.quantized import simulate_quantized, with_drain


@pytest.fixture(scope="module")
def weights(tmp_path_factory, dodgenet):
    torch.manual_seed(3)
    model = dodgenet.build()
    with torch.no_grad():  # strong enough that the output layer spikes on ~2k events
        for index, gain in ((2, 3.0), (6, 3.0), (11, 4.0), (13, 8.0)):
            model[index].weight.mul_(gain)
    path = tmp_path_factory.mktemp("weights") / "dodgenet.pt"
    torch.save(model.state_dict(), path)
    return path


@pytest.fixture(scope="module")
def compiled(weights, tmp_path_factory):
    return compile_dodgenet(weights, "kapoho-bay", tmp_path_factory.mktemp("build") / "b")


def test_chip_counts_equal_the_quantized_graph_on_the_same_windows(compiled):
    program, model = compiled.program, compiled.model
    samples = synthesize_set("ball_indoor_normal", 3, seed=5)
    result = evaluate_set(program, model, samples, 30, use_kep=False)
    # Independent path: the same binned windows as a raster through the quantized graph.
    raster = np.stack([window_spikes(samples, i, 30) for i in range(3)], axis=1).astype(np.int64)
    run = simulate_quantized(compiled.build.qgraph, program.target, with_drain(raster, 7))
    assert np.array_equal(result.chip_counts, run.output_counts())
    assert result.chip_counts.sum() > 0
    labels = samples.labels
    decided = np.where(result.chip_counts[:, 0] == result.chip_counts[:, 1], -1,
                       result.chip_counts.argmax(1))
    assert result.chip_success == pytest.approx(float((decided == labels).mean()))


def test_a_longer_drain_is_run_on_chip_and_in_float_alike(compiled):
    program, model = compiled.program, compiled.model
    samples = synthesize_set("ball_indoor_normal", 3, seed=5)
    short = evaluate_set(program, model, samples, 30, use_kep=False)
    long = evaluate_set(program, model, samples, 30, use_kep=False, drain_steps=25)
    raster = np.stack([window_spikes(samples, i, 30) for i in range(3)], axis=1).astype(np.int64)
    run = simulate_quantized(compiled.build.qgraph, program.target, with_drain(raster, 25))
    assert np.array_equal(long.chip_counts, run.output_counts())
    assert (short.drain_steps, long.drain_steps) == (7, 25)
    assert np.all(long.chip_counts >= short.chip_counts) and long.chip_counts.sum() > short.chip_counts.sum()
    from snncompiler.dodging.train import accuracy, output_counts
    windows = window_set(samples, 30, False)
    float_long = output_counts(model, windows, 30, n_drain=25)
    assert np.all(float_long >= output_counts(model, windows, 30))
    assert long.float_success == accuracy(float_long, samples.labels)


def test_window_addresses_are_the_binned_spikes():
    samples = synthesize_set("human_indoor_normal", 2, seed=2)
    step, address = window_addresses(samples, 1, 50)
    spikes = window_spikes(samples, 1, 50)
    assert step.size == int(spikes.sum()) > 0
    assert step.max() < 50
    # Eq. 3 decoded back: A = 2 (x H + y) + p.
    p, xy = address % 2, address // 2
    x, y = xy // 128, xy % 128
    assert np.all(spikes[step, p, y, x] == 1)


def test_kep_keeps_fewer_events_in_the_window():
    samples = synthesize_set("ball_indoor_normal", 3, seed=1)
    raw, kept = window_set(samples, 100, False), window_set(samples, 100, True)
    assert np.all(kept.n_events() < raw.n_events())
    assert np.all(kept.n_events() > 0)


def test_eval_command_writes_table_plot_and_json(weights, tmp_path, capsys):
    code = main(["eval", "--synth", "2", "--sets", "ball_indoor_normal", "--windows", "30",
                 "--kep", "on", "--weights", str(weights), "-o", str(tmp_path / "ev")])
    assert code == 0
    rows = json.loads((tmp_path / "ev" / "eval.json").read_text())
    assert len(rows) == 1 and rows[0]["kep"] is True and rows[0]["n_samples"] == 2
    assert (tmp_path / "ev" / "eval.png").stat().st_size > 1000
    assert "| ball_indoor_normal | 30 | yes | 2 |" in capsys.readouterr().out
    assert rows[0]["drain_steps"] == 7
    assert "Outputs read 7 steps after each window" in (tmp_path / "ev" / "eval.md").read_text()


def test_eval_drain_steps_option_compiles_its_own_build(weights, tmp_path):
    code = main(["eval", "--synth", "2", "--sets", "ball_indoor_normal", "--windows", "30",
                 "--kep", "off", "--no-float", "--drain-steps", "20", "--weights", str(weights),
                 "-o", str(tmp_path / "ev")])
    assert code == 0
    assert json.loads((tmp_path / "ev" / "eval.json").read_text())[0]["drain_steps"] == 20
    assert (tmp_path / "ev" / "build-dodgenet-drain20").is_dir()


def test_a_set_cut_into_chunks_scores_as_the_whole_set(weights, compiled, monkeypatch):
    """Five samples in chunks of two, KEP on (each chunk seeds KEP by its samples' index in the
    whole set, and renders only its own samples): merged, the chunks give the whole set's result."""
    from snncompiler.dodging import evaluate
    samples = synthesize_set("ball_indoor_normal", 5, seed=4)
    whole = evaluate_set(compiled.program, None, samples, 30, use_kep=True, seed=4,
                         drain_steps=compiled.drain_steps)
    monkeypatch.setattr(evaluate, "CHUNK_SAMPLES", 2)
    task = evaluate.EvalTask(Path("the-build"), weights, "ball_indoor_normal", 30, True, False,
                             None, None, 5, 4)
    assert [(c.start, c.stop) for c in evaluate.chunks(task)] == [(0, 2), (2, 4), (4, 5)]
    seen = []
    [merged] = evaluate.evaluate_tasks([task], 1, {Path("the-build"): compiled},
                                       progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 3), (2, 3), (3, 3)]
    assert np.array_equal(merged.chip_counts, whole.chip_counts)
    for key in ("n_samples", "chip_success", "mean_events_raw", "mean_events_used"):
        assert getattr(merged, key) == getattr(whole, key), key
    assert merged.energy_uj == pytest.approx(whole.energy_uj, rel=1e-12)


def test_a_network_cached_without_its_float_model_gets_it_when_asked(weights, compiled, monkeypatch):
    from snncompiler.dodging import evaluate
    monkeypatch.setattr(evaluate, "_NETWORKS", {})
    chip_only = evaluate.EvalTask(compiled.build.path, weights, "ball_indoor_normal", 30, False,
                                  False, None, None, 1, 0)
    assert evaluate._network(chip_only).model is None
    with_float = evaluate._network(replace(chip_only, with_float=True))
    assert with_float.model is not None
    assert evaluate._network(chip_only) is with_float  # kept for the later tasks


@pytest.mark.slow
def test_eval_on_two_jobs_equals_one_job_bit_for_bit(weights, tmp_path, monkeypatch):
    """Two sets x two KEP modes, each cut into one-sample chunks (the parent cuts them, so the
    chunks of a set land on both workers): eval.json byte-identical to --jobs 1."""
    from snncompiler.dodging import evaluate
    monkeypatch.setattr(evaluate, "CHUNK_SAMPLES", 1)
    common = ["eval", "--synth", "2", "--sets", "ball_indoor_normal", "human_outdoor_low",
              "--windows", "30", "--weights", str(weights)]
    assert main([*common, "-o", str(tmp_path / "one"), "--jobs", "1"]) == 0
    assert main([*common, "-o", str(tmp_path / "two"), "--jobs", "2"]) == 0
    one = (tmp_path / "one" / "eval.json").read_bytes()
    assert one == (tmp_path / "two" / "eval.json").read_bytes()
    assert len(json.loads(one)) == 4


def test_jobs_below_one_is_a_user_error(weights, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:  # refused by argparse, before any work
        main(["eval", "--synth", "2", "--sets", "ball_indoor_normal", "--windows", "30",
              "--weights", str(weights), "-o", str(tmp_path / "ev"), "--jobs", "0"])
    assert exit_info.value.code == 2
    assert "argument --jobs: 0 is outside [1, 64]" in capsys.readouterr().err


def test_a_self_describing_checkpoint_is_evaluated_as_the_network_it_describes(dodgenet, tmp_path):
    """A DodgeNet variant the definition cannot load (its first layer with synaptic delays)
    compiles and runs from its own checkpoint; plain weights go with the definition."""
    import snncompiler.nn as snn
    from snncompiler.dodging.evaluate import DEFINITION, load_float_model, network_files
    from snncompiler.frontends.checkpoint import save_checkpoint
    torch.manual_seed(4)
    model = dodgenet.build()
    plain = tmp_path / "plain.pt"
    torch.save(model.state_dict(), plain)
    assert network_files(plain) == {"model": str(DEFINITION), "weights": str(plain)}
    model.conv1 = snn.Conv2d(2, 16, 3, padding=1, delays=True)
    model.conv1.delay.fill_(3)
    variant = save_checkpoint(tmp_path / "variant.pt", model, dodgenet.INPUT_SHAPE)
    assert network_files(variant) == {"model": str(variant)}
    assert int(load_float_model(variant).conv1.delay.max()) == 3
    built = compile_dodgenet(variant, "kapoho-bay", tmp_path / "build")
    assert built.build.qgraph.layer("conv1").max_delay == 3
