"""A LASA letter end to end: load, train, fit, generate, evaluate, against the CLI on the .mat."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kdmp


def test_lasa_letter_end_to_end(lasa_dir, run_kdmp, tmp_path):
    t, x = kdmp.lasa.load("GShape", demo=1, data_dir=lasa_dir)
    assert t.shape == (1000,) and x.shape == (1000, 2)
    assert t.dtype == np.float64 and x.dtype == np.float64
    assert np.abs(x[-1]).max() < 1.0  # LASA demos end at the origin (the target)
    assert "GShape" in kdmp.lasa.names() and len(kdmp.lasa.names(single_stroke=True)) == 26
    # The default data directory is the workspace cache the CLI uses.
    t2, x2 = kdmp.lasa.load("GShape", demo=2, data_dir=lasa_dir)
    assert not np.array_equal(x, x2)

    out = tmp_path / "model"
    model = kdmp.train([(t, x), (t2, x2)], delays=20, subsample=10, epochs=300, seed=1,
                       progress=False, names=["GShape#1", "GShape#2"], out=out)
    assert model.subsample == 10 and model.dt == pytest.approx(10 * (t[1] - t[0]))
    prim = model.fit((t, x), name="GShape#1")
    assert prim.samples == 100
    y = prim.generate(steps=80)
    assert y.shape == (80, 2) and np.isfinite(y).all()
    np.testing.assert_array_equal(y[0], x[0])

    far = prim.generate(goal=[-2.0, 3.0], steps=2000)
    np.testing.assert_allclose(far[-1], [-2.0, 3.0], atol=1e-6)

    # The CLI reads the same .mat file (the same fetch and checksum route): its own fit of the
    # Python-trained model names the demo as Python was told to, with the same 100 samples
    # and the same primitive.
    mat = lasa_dir / "GShape.mat"
    k = tmp_path / "g.k.json"
    run_kdmp("fit", "--model", out, "--demo", mat, "--demo-index", 1, "--out", k)
    want = json.loads(k.read_text())
    assert want["format"] == "kdmp-primitive-1" and want["demo"] == "GShape#1"
    cli = want["primitive"]
    assert cli["samples"] == 100
    np.testing.assert_array_equal(np.array(cli["start"]), x[0])
    # One pipeline: the CLI's primitive is Python's (same model, demo, name and defaults).
    np.testing.assert_allclose(np.array(cli["k"]).reshape(prim.K.shape), prim.K, rtol=1e-12, atol=1e-14)

    res = kdmp.eval(model, [(t, x), kdmp.lasa.load("GShape", demo=3, data_dir=lasa_dir)],
                    names=["GShape#1", "GShape#3"])
    rows = res["demos"]
    assert [r["train"] for r in rows] == [True, False]
    assert all(r["single_pred"] is not None and r["single_pred"] >= 0 for r in rows)
    ev = tmp_path / "eval.json"
    run_kdmp("eval", "--model", out, "--demos", mat, "--json", ev)
    cli = json.loads(ev.read_text())["demos"][0]
    assert rows[0]["single_pred"] == pytest.approx(cli["single_pred"], rel=1e-9)
    assert rows[0]["dtw"] == pytest.approx(cli["dtw"], rel=1e-9)
