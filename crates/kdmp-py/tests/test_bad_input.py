"""Bad input is a Python exception with a one-line message naming the argument; never a panic."""

from __future__ import annotations

import math

import numpy as np
import pytest

import kdmp
from conftest import DELAYS, reach


def one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg, msg
    assert "panic" not in msg.lower() and "internal error" not in msg, msg
    return msg


GOOD = reach(2, 60)


@pytest.mark.parametrize(
    "demo, exc, words",
    [
        (GOOD.astype(np.float32), ValueError, ["dtype float32", "float64"]),
        (GOOD.astype(np.int64), ValueError, ["dtype int64"]),
        (GOOD[:, 0], ValueError, ["shape (60,)", "x[:, None]"]),
        (GOOD[None], ValueError, ["shape (1, 60, 2)"]),
        (np.zeros((0, 2)), ValueError, ["no samples"]),
        (np.where(np.arange(120).reshape(60, 2) == 77, np.nan, GOOD), ValueError, ["[38, 1] = nan", "not finite"]),
        (np.where(np.arange(120).reshape(60, 2) == 8, np.inf, GOOD), ValueError, ["[4, 0] = inf"]),
        (GOOD.tolist(), TypeError, ["sequence of 60 items"]),
        ("demo.csv", TypeError, ["got str"]),
        ((np.arange(60.0), GOOD[:50]), ValueError, ["t has 60 samples, x has 50"]),
        ((np.arange(60.0)[::-1].copy(), GOOD), ValueError, ["is not after"]),
        ((np.r_[np.arange(59.0), 70.0], GOOD), ValueError, ["resample to a fixed step"]),
        ((np.arange(60), GOOD), ValueError, ["t: dtype int64"]),
    ],
)
def test_bad_demo_arrays(model2, demo, exc, words):
    with pytest.raises(exc) as e:
        model2.fit(demo)
    msg = one_line(e)
    assert msg.startswith("demo"), msg
    for w in words:
        assert w in msg, msg


def test_non_contiguous_and_fortran_arrays_are_fine(model2):
    a = model2.fit(np.asfortranarray(GOOD)).K
    b = model2.fit(np.repeat(GOOD, 2, axis=0)[::2]).K
    np.testing.assert_array_equal(a, model2.fit(GOOD).K)
    np.testing.assert_array_equal(b, a)


def test_model_mismatch_and_too_short(model2):
    with pytest.raises(ValueError) as e:
        model2.fit(reach(3, 60))
    assert "demo: state dimension 3, but the model has 2" == one_line(e)
    with pytest.raises(ValueError) as e:
        model2.fit(GOOD[:2])
    assert "need at least 3" in one_line(e)


def test_bad_fit_options(model2):
    with pytest.raises(TypeError) as e:
        model2.fit(GOOD, noise_sigmaa=0.1)
    assert "unexpected option `noise_sigmaa`" in one_line(e) and "noisy_fit_sigma" in str(e.value)
    with pytest.raises(ValueError) as e:
        model2.fit(GOOD, noisy_fit_sigma=-1.0)
    assert "noisy_fit_sigma" in one_line(e) and "must be finite and >= 0" in str(e.value)
    with pytest.raises(ValueError) as e:
        model2.fit(GOOD, noisy_fit_copies=1.5)
    assert one_line(e).startswith("noisy_fit_copies = 1.5")
    with pytest.raises(ValueError) as e:
        model2.fit(GOOD, settle_residual=1.0)
    assert "settle_residual" in one_line(e)
    with pytest.raises(TypeError):
        model2.fit(GOOD, rel_tol="small")
    with pytest.raises(ValueError) as e:
        model2.fit(GOOD, scale_factor=2.0)
    assert "the model's" in one_line(e)
    with pytest.raises(ValueError):
        model2.fit(GOOD, subsample=0)
    with pytest.raises(ValueError) as e:
        model2.fit((np.arange(60.0), GOOD), dt=0.1)
    assert "dt must not be given" in one_line(e)
    with pytest.raises(ValueError):
        model2.fit(GOOD, dt=-1.0)
    # Accepted: infinities where the parameter allows them, None for a default, 0 for no budget.
    p = model2.fit(GOOD, relift_tolerance=math.inf, goal_padding=None, noisy_fit_column_budget=0)
    assert p.params["noisy_fit_column_budget"] is None and p.params["goal_padding"] is None


def test_bad_eval_options(model2):
    with pytest.raises(TypeError) as e:
        kdmp.eval(model2, [GOOD], readuot="decoder")
    assert "unexpected option `readuot`" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.eval(model2, [GOOD], readout="psi")
    assert "'state-inclusive', 'decoder'" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.eval(model2, [GOOD], filter="drop", filter_tol=-1.0)
    assert "must be finite and >= 0" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.eval(model2, [GOOD[: DELAYS + 1]])
    assert f"demos[0]: {DELAYS + 1} samples" in one_line(e)
    res = kdmp.eval(model2, [GOOD], readout="state_inclusive", stable_fit=True)
    assert res["readout"] == "state_inclusive" and res["stable_fit"] is True
    # The stable fit is a fit option, not a filter.
    with pytest.raises(ValueError) as e:
        kdmp.eval(model2, [GOOD], filter="stable-fit")
    assert "'none', 'drop', 'stabilize'" in one_line(e)
    with pytest.raises(TypeError) as e:
        kdmp.eval(model2, [GOOD], stable_fit="yes")
    assert "stable_fit: expected True or False" in one_line(e)


def test_bad_generate_and_step_arguments(model2):
    prim = model2.fit(GOOD)
    with pytest.raises(ValueError) as e:
        prim.generate(start=[1.0, 2.0, 3.0])
    assert "start: 3 values" in one_line(e)
    with pytest.raises(ValueError) as e:
        prim.generate(goal=np.array([np.nan, 0.0]))
    assert "goal[0] = nan" in one_line(e)
    with pytest.raises(ValueError):
        prim.generate(start=np.array([1, 2]))  # an int64 array: the dtype is named
    with pytest.raises(TypeError):
        prim.generate(start="0,0")
    with pytest.raises(ValueError):
        prim.generate(steps=0)
    with pytest.raises(OverflowError):
        prim.generate(steps=-1)
    for kw in [dict(tau=0.0), dict(tau=math.nan), dict(dt=-0.1)]:
        with pytest.raises(ValueError) as e:
            prim.generate(steps=10, **kw)
        assert "invalid parameter" in one_line(e)
    with pytest.raises(ValueError) as e:
        prim.generate(start=[0.5, 0.5], goal=[0.5, 0.5])
    assert "coincide" in one_line(e)
    with pytest.raises(ValueError) as e:
        prim.step([1.0])
    assert "observed: 1 values" in one_line(e)
    with pytest.raises(ValueError):
        prim.step([math.inf, 0.0])
    with pytest.raises(ValueError):
        prim.reset(tau=-1.0)
    # A list of ints is fine (numbers).
    assert prim.generate(start=[1, 0], steps=5)[0].tolist() == [1.0, 0.0]


def test_bad_train_input(tmp_path):
    with pytest.raises(TypeError) as e:
        kdmp.train(GOOD, progress=False)
    assert "for a single demo pass [x]" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.train([], progress=False)
    assert "empty" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.train([GOOD, reach(3, 60)], delays=DELAYS, epochs=1, progress=False)
    assert "demos[1]: state dimension 3, but demos[0] has 2" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.train([GOOD[:10]], delays=20, epochs=1, progress=False)
    assert "demos[0]: 10 samples" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.train([GOOD], names=["a", "b"], progress=False)
    assert "2 names for 1 demos" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.train([GOOD], resume=True, progress=False)
    assert "needs out=DIR" in one_line(e)
    with pytest.raises(FileNotFoundError) as e:
        kdmp.train([GOOD], config=tmp_path / "nope.toml", progress=False)
    assert "nope.toml" in one_line(e)
    bad = tmp_path / "bad.toml"
    bad.write_text(kdmp.default_config().replace("lr = ", "lr = -"))
    with pytest.raises(ValueError) as e:
        kdmp.train([GOOD], delays=DELAYS, config=bad, progress=False)
    assert "bad.toml" in one_line(e) and "optimizer.lr" in str(e.value)
    with pytest.raises(ValueError):
        kdmp.train([GOOD], subsample=0, progress=False)
    with pytest.raises(OverflowError):
        kdmp.train([GOOD], delays=-1, progress=False)


def test_bad_model_directories(model2, tmp_path):
    with pytest.raises(ValueError) as e:
        kdmp.load(tmp_path / "missing")
    assert "kdmp.json" in one_line(e) and "kdmp train" in str(e.value)
    d = tmp_path / "m"
    model2.save(d)
    meta = (d / "kdmp.json").read_text()
    (d / "kdmp.json").write_text(meta.replace('"delays": 5', '"delays": 6'))
    with pytest.raises(ValueError) as e:
        kdmp.load(d)
    assert "model.input_dim" in one_line(e)
    (d / "kdmp.json").write_text("{")
    with pytest.raises(ValueError) as e:
        kdmp.load(d)
    assert "invalid JSON" in one_line(e)
    (d / "kdmp.json").write_text(meta)
    (d / "model.safetensors").write_bytes(b"\0" * 20)
    with pytest.raises(ValueError) as e:
        kdmp.load(d)
    assert "model.safetensors" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.Primitive.from_json('{"format": "something-else"}')
    assert "not a kdmp primitive" in one_line(e)


def test_bad_lasa_requests(lasa_dir):
    with pytest.raises(ValueError) as e:
        kdmp.lasa.load("GShap")
    assert "GShap" in one_line(e)
    with pytest.raises(ValueError) as e:
        kdmp.lasa.load("GShape", demo=8, data_dir=lasa_dir)
    assert "demos 1..=7" in one_line(e)
    with pytest.raises(ValueError):
        kdmp.lasa.load("GShape", demo=0, data_dir=lasa_dir)
