"""The model directory is shared with the `kdmp` CLI: trained by either, used by the other."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kdmp
from conftest import DELAYS, EPOCHS, reach, write_csv

DT = 0.01


def safetensors(path):
    """(header as a dict, tensor bytes) of a safetensors file: its JSON header's key order is a
    hash map's, which differs between processes, so compare the parsed header."""
    raw = path.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    return json.loads(raw[8 : 8 + n]), raw[8 + n :]


def pair(x: np.ndarray):
    """(t, x) with the times the CSV file holds."""
    return np.array([j * DT for j in range(len(x))]), x


@pytest.fixture(scope="module")
def csv_demos(tmp_path_factory):
    d = tmp_path_factory.mktemp("csv")
    xs = [reach(3, 70, 0.0), reach(3, 70, 0.5)]
    paths = [write_csv(d / f"reach{i + 1}.csv", x, DT) for i, x in enumerate(xs)]
    return xs, paths


@pytest.fixture(scope="module")
def cli_model(tmp_path_factory, csv_demos, run_kdmp):
    _, paths = csv_demos
    out = tmp_path_factory.mktemp("cli") / "model"
    run_kdmp("train", "--demos", *paths, "--delays", DELAYS, "--epochs", EPOCHS,
             "--seed", 4, "--quiet", "--out", out)
    return out


def test_cli_trained_model_loads_in_python(cli_model, csv_demos):
    xs, _ = csv_demos
    model = kdmp.load(cli_model)
    assert (model.state_dim, model.delays, model.subsample) == (3, DELAYS, 1)
    assert model.training_demos == ["reach1", "reach2"]
    assert model.path == cli_model and model.dt == pytest.approx(DT)
    assert "epochs = %d" % EPOCHS in model.config
    prim = model.fit(pair(xs[1]), name="reach2")
    assert prim.dt == pytest.approx(DT) and prim.samples == 70
    y = prim.generate()
    assert y.shape == (70, 3) and y.dtype == np.float64
    np.testing.assert_array_equal(y[0], xs[1][0])
    # It arrives: far past the demo's end the motion rests at the demo's goal.
    far = prim.generate(steps=10 * 70)
    np.testing.assert_allclose(far[-1], xs[1][-1], atol=1e-6)


def test_python_trained_model_is_used_by_the_cli(csv_demos, run_kdmp, tmp_path, cli_model):
    xs, paths = csv_demos
    out = tmp_path / "py-model"
    model = kdmp.train([pair(x) for x in xs], delays=DELAYS, epochs=EPOCHS, seed=4,
                       progress=False, names=["reach1", "reach2"], out=out)
    assert model.path == out
    for f in ["kdmp.json", "config.toml", "model.safetensors", "checkpoint.safetensors"]:
        assert (out / f).is_file(), f
    # The same demos, seed and options as the CLI's model: the same weights, bit for bit.
    # (A failure here after a source change means the `kdmp` binary and the package were built
    # from different sources: rebuild both.)
    assert safetensors(out / "model.safetensors") == safetensors(cli_model / "model.safetensors")
    assert (out / "config.toml").read_text() == (cli_model / "config.toml").read_text()
    # The CLI fits, generates and evaluates with the Python-trained directory ...
    kfile = tmp_path / "k.json"
    run_kdmp("fit", "--model", out, "--demo", paths[0], "--out", kfile)
    gen = tmp_path / "gen.csv"
    p = run_kdmp("generate", "--model", out, "--koopman", kfile, "--steps", 30, "--out", gen)
    assert "generated 30 samples" in p.stdout
    assert np.loadtxt(gen, delimiter=",", skiprows=1).shape == (30, 4)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    run_kdmp("eval", "--model", out, "--demos", *paths, "--json", a)
    run_kdmp("eval", "--model", cli_model, "--demos", *paths, "--json", b)
    da, db = json.loads(a.read_text())["demos"], json.loads(b.read_text())["demos"]
    assert [r["single_pred"] for r in da] == [r["single_pred"] for r in db]
    # ... and Python's primitives from either directory are the same.
    other = kdmp.load(cli_model)
    np.testing.assert_array_equal(model.fit(pair(xs[0])).K, other.fit(pair(xs[0])).K)


def test_save_and_load_round_trip(model2, demos2, tmp_path):
    assert model2.path is None
    d = tmp_path / "saved"
    model2.save(d)
    with pytest.raises(FileExistsError, match="already holds a model"):
        model2.save(d)
    model2.save(d, overwrite=True)
    assert (d / "checkpoint.safetensors").is_file()
    back = kdmp.load(d)
    assert back.config == model2.config
    assert (back.scale_factor, back.delays, back.columns) == (model2.scale_factor, model2.delays, model2.columns)
    a = model2.fit(demos2[0], dt=0.01)
    b = back.fit(demos2[0], dt=0.01)
    np.testing.assert_array_equal(a.K, b.K)
    np.testing.assert_array_equal(a.generate(steps=200), b.generate(steps=200))
    # Resuming the saved directory continues the run (its checkpoint was saved with it).
    more = kdmp.train(demos2, delays=DELAYS, epochs=EPOCHS + 5, seed=3, progress=False, dt=0.01,
                      out=d, resume=True)
    assert not np.array_equal(more.fit(demos2[0], dt=0.01).K, a.K)


def test_eval_matches_the_cli(cli_model, csv_demos, run_kdmp, tmp_path):
    xs, paths = csv_demos
    model = kdmp.load(cli_model)
    res = kdmp.eval(model, [pair(x) for x in xs], names=["reach1", "reach2"])
    out = tmp_path / "eval.json"
    run_kdmp("eval", "--model", cli_model, "--demos", *paths, "--json", out)
    want = json.loads(out.read_text())
    assert [d["name"] for d in res["demos"]] == ["reach1", "reach2"]
    assert all(d["train"] for d in res["demos"])
    for key in ["readout", "noisy_fit_sigma", "kfit", "filter", "noisy_fit_column_budget", "subsample"]:
        assert res[key] == want[key], key
    for got, exp in zip(res["demos"], want["demos"]):
        for key in ["single_pred", "single_lin", "noisy_pred", "dtw", "final_point_error", "rank"]:
            assert got[key] == pytest.approx(exp[key], rel=1e-9), key
    other = kdmp.eval(model, [pair(xs[0])], names=["new"], readout="decoder")
    assert other["readout"] == "decoder" and other["demos"][0]["train"] is False
