"""Several Python threads on the same objects: results equal the single-threaded ones bit for
bit, the GIL released in the long calls, absurd sizes a ValueError before any allocation."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import kdmp
from conftest import DELAYS, reach

THREADS = 8


def test_eight_threads_generate_from_one_primitive_bit_for_bit(model2, demos2):
    prim = model2.fit(demos2[0])
    # Each thread its own request (start, goal, tau, rate, length), several times over.
    requests = [
        dict(start=demos2[0][0] + 0.05 * k, goal=demos2[0][-1] - 0.02 * k, tau=0.5 + 0.25 * k,
             dt=0.01 / (1 + k % 3), steps=400 + 37 * k)
        for k in range(THREADS)
    ]
    alone = [prim.generate(**r) for r in requests]
    barrier = threading.Barrier(THREADS)

    def run(k):
        barrier.wait()  # every thread inside generate at the same time
        return [prim.generate(**requests[k]) for _ in range(5)]

    with ThreadPoolExecutor(THREADS) as pool:
        together = list(pool.map(run, range(THREADS)))
    for k in range(THREADS):
        for y in together[k]:
            np.testing.assert_array_equal(y, alone[k])


def test_steps_from_several_threads_are_serialised_on_one_stepper(model2, demos2):
    prim = model2.fit(demos2[0])
    # One loop per primitive: concurrent `step` calls on one primitive run one at a time, so
    # THREADS x 20 steps fed the demo's start advance the one stepper THREADS x 20 times, as
    # the same number of steps from one thread does.
    x0 = demos2[0][0]
    ref = prim.__class__.from_json(prim.to_json())
    expected = [ref.step(x0) for _ in range(THREADS * 20)][-1]
    with ThreadPoolExecutor(THREADS) as pool:
        list(pool.map(lambda _: [prim.step(x0) for _ in range(20)], range(THREADS)))
    np.testing.assert_array_equal(prim.step(x0), ref.step(x0))
    assert np.isfinite(expected).all()


def test_training_in_one_thread_while_another_generates(demos2, model2):
    prim = model2.fit(demos2[1])
    kw = dict(delays=DELAYS, epochs=80, seed=5, progress=False, dt=0.01)
    trained_alone = kdmp.train(demos2, **kw).fit(demos2[0])
    generated_alone = prim.generate(steps=2000, tau=1.5)
    out = {}
    started = threading.Event()

    def train():
        started.set()
        out["trained"] = kdmp.train(demos2, **kw).fit(demos2[0])

    t = threading.Thread(target=train)
    t.start()
    started.wait()
    generated = [prim.generate(steps=2000, tau=1.5) for _ in range(20)]
    t.join()
    np.testing.assert_array_equal(out["trained"].K, trained_alone.K)
    np.testing.assert_array_equal(
        out["trained"].generate(steps=300), trained_alone.generate(steps=300)
    )
    for y in generated:
        np.testing.assert_array_equal(y, generated_alone)


def test_generate_releases_the_gil(model2, demos2):
    prim = model2.fit(demos2[0])
    ticks = 0
    done = threading.Event()

    def count():
        nonlocal ticks
        while not done.is_set():
            ticks += 1

    t = threading.Thread(target=count)
    t.start()
    try:
        before = ticks
        prim.generate(steps=3_000_000)
        during = ticks - before
    finally:
        done.set()
        t.join()
    # With the GIL held for the whole call the counter would advance only at the switch
    # interval's forced hand-overs (5 ms each); released, it runs freely.
    assert during > 10_000, during


@pytest.mark.parametrize("steps", [1_000_000_000, 10**18])
def test_absurd_steps_are_a_value_error_at_once(model2, demos2, steps):
    prim = model2.fit(demos2[0])
    with pytest.raises(ValueError, match="MAX_GENERATE_VALUES"):
        prim.generate(steps=steps)


@pytest.mark.parametrize("tau", [1e-300, 1e-9])
def test_absurd_tau_is_a_value_error_at_once(model2, demos2, tau):
    prim = model2.fit(demos2[0])
    with pytest.raises(ValueError):
        prim.generate(tau=tau, steps=10)
    with pytest.raises(ValueError):
        prim.reset(tau=tau)
    with pytest.raises(ValueError):
        prim.generate(tau=1e300)  # the default length: 1e300 demo durations


def test_absurd_cycles_are_a_value_error(model2):
    t = np.linspace(0.0, 2 * np.pi, 81)[:-1]
    cycle = np.stack([np.cos(t), np.sin(2 * t)], axis=1)
    rh = model2.fit(cycle, kind="rhythmic")
    with pytest.raises(ValueError):
        rh.generate(steps=1_000_000_000)
