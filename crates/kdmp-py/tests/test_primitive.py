"""Issue 13's Primitive through Python: arrival, new goal, tau and rate, closed loop, pickling."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

import kdmp


@pytest.fixture(scope="module")
def prim(model2, demos2):
    return model2.fit(demos2[0], dt=0.01)


def test_reconstruction_covers_the_demo_and_arrives(prim, demos2):
    x = demos2[0]
    y = prim.generate()
    assert y.shape == x.shape
    np.testing.assert_array_equal(y[0], x[0])
    np.testing.assert_array_equal(prim.start, x[0])
    np.testing.assert_array_equal(prim.goal, x[-1])
    far = prim.generate(steps=20 * len(x))
    np.testing.assert_allclose(far[-1], x[-1], atol=1e-8)
    assert prim.report["rank"] >= 1 and prim.params["scale_factor"] > 0


def test_arrival_is_exact_and_the_readout_and_blend_are_options(model2, prim, demos2):
    x = demos2[0]
    y = prim.generate()
    # The arrival blend: exactly at the goal at the demo's end and after.
    np.testing.assert_array_equal(y[-1], x[-1])
    assert prim.params["readout"] == "rollout" and prim.params["arrival_window"] > 0
    rows = model2.fit(x, dt=0.01, readout="state_rows", arrival_window=0.0, deviation_decay=1.0)
    assert rows.params["readout"] == "state_rows"
    # Without the blend the rollout only converges: not yet at the goal at the demo's end.
    assert np.abs(rows.generate()[-1] - x[-1]).max() > 0
    with pytest.raises(TypeError):
        model2.fit(x, dt=0.01, readout=1)
    with pytest.raises(ValueError):
        model2.fit(x, dt=0.01, readout="decoder")
    with pytest.raises(ValueError):
        model2.fit(x, dt=0.01, deviation_decay=0.0)


def test_new_start_and_goal(prim, demos2):
    x = demos2[0]
    start, goal = x[0] + [0.3, -0.2], x[-1] + [0.5, 0.5]
    y = prim.generate(start=start, goal=goal, steps=40 * len(x))
    np.testing.assert_array_equal(y[0], start)
    np.testing.assert_allclose(y[-1], goal, atol=1e-6)


def test_tau_and_output_rate(prim, demos2):
    x = demos2[0]
    slow = prim.generate(tau=2.0)
    assert slow.shape == (2 * (len(x) - 1) + 1, 2)
    fine = prim.generate(dt=0.001)
    assert fine.shape == (10 * (len(x) - 1) + 1, 2)
    base = prim.generate()
    # Every 10th sample at a 10x rate is (to interpolation error) the demo-rate motion.
    np.testing.assert_allclose(fine[::10], base, atol=1e-6 * np.abs(x).max() + 1e-9)
    np.testing.assert_allclose(slow[::2], base, atol=1e-6 * np.abs(x).max() + 1e-9)


def test_closed_loop_follows_and_recovers_from_a_push(prim, demos2):
    x = demos2[0]
    prim.reset()
    state = x[0].copy()
    path = [state]
    for k in range(20 * len(x)):
        if k == 20:
            state = state + [0.2, -0.2]  # a push
        state = prim.step(state)
        path.append(state)
    path = np.array(path)
    np.testing.assert_allclose(path[-1], x[-1], atol=1e-4)
    # reset() restarts the loop: the first command is the same again.
    prim.reset()
    a = prim.step(x[0])
    prim.reset()
    np.testing.assert_array_equal(prim.step(x[0]), a)


def test_pickle_and_json_round_trip(prim):
    back = pickle.loads(pickle.dumps(prim))
    np.testing.assert_array_equal(back.K, prim.K)
    np.testing.assert_array_equal(back.generate(steps=50), prim.generate(steps=50))
    again = kdmp.Primitive.from_json(prim.to_json())
    # A hand-edited text whose parts do not fit together is a ValueError, not a crash.
    broken = json.loads(prim.to_json())
    broken["k"] = broken["k"][:-1]
    with pytest.raises(ValueError, match="inconsistent primitive"):
        kdmp.Primitive.from_json(json.dumps(broken))
    np.testing.assert_array_equal(again.eigenvalues, prim.eigenvalues)


def test_fit_is_deterministic_and_named_noise(model2, demos2):
    noisy = dict(dt=0.01, noisy_fit_sigma=0.015, noisy_fit_copies=4)
    a = model2.fit(demos2[1], name="reach", **noisy)
    b = model2.fit(demos2[1], name="reach", **noisy)
    c = model2.fit(demos2[1], name="other", **noisy)
    assert a.report["copies"] == 4 and a.params["noisy_fit_sigma"] == 0.015
    np.testing.assert_array_equal(a.K, b.K)
    assert not np.array_equal(a.K, c.K)  # the name seeds the noisy copies
    d = model2.fit(demos2[1], name="other", noisy_fit_stream=a.params["noisy_fit_stream"], **noisy)
    np.testing.assert_array_equal(a.K, d.K)


def test_rhythmic_kind_repeats_the_cycle(model2):
    # One cycle of a closed figure (40 samples, period = the whole demo): the rhythmic fit
    # repeats it with no amplitude loss, every generated cycle equal to the first.
    p = 40
    s = 2 * np.pi * np.arange(p) / p
    cycle = np.stack([np.cos(s) + 0.3 * np.cos(2 * s), np.sin(s)], axis=1)
    prim = model2.fit(cycle, dt=0.01, kind="rhythmic")
    y = prim.generate(steps=5 * p)
    assert y.shape == (5 * p, 2)
    amp = [np.ptp(y[k * p:(k + 1) * p], axis=0) for k in range(5)]
    np.testing.assert_allclose(amp[-1], amp[0], rtol=1e-6)
    np.testing.assert_allclose(y[4 * p:5 * p], y[:p], atol=1e-6 * np.abs(cycle).max())
    np.testing.assert_allclose(y[:p], cycle, atol=1e-6 * np.abs(cycle).max())
    # The rhythmic kind steps in closed loop too: fed the cycle's own samples, its commands are
    # the cycle's next samples (a stepper that ignored its kind, or the phase, would not be).
    commands = np.array([prim.step(cycle[k]) for k in range(p)])
    np.testing.assert_allclose(commands[:-1], cycle[1:], atol=1e-6 * np.abs(cycle).max())
    with pytest.raises(TypeError):
        model2.fit(cycle, dt=0.01, kind=3)
    with pytest.raises(ValueError):
        model2.fit(cycle, dt=0.01, kind="periodic")
