"""Training from Python: 7-D demos, determinism, the GIL released, Ctrl-C with a checkpoint."""

from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

import kdmp
from conftest import DELAYS, EPOCHS, reach


def test_seven_dimensional_demos(tmp_path):
    demos = [reach(7, 90, p) for p in (0.0, 0.3, 0.6)]
    model = kdmp.train(demos, delays=DELAYS, epochs=EPOCHS, seed=2, progress=False, dt=0.002)
    assert (model.state_dim, model.delays, model.dt) == (7, DELAYS, 0.002)
    assert model.columns == [f"x{i}" for i in range(1, 8)]
    new = reach(7, 120, 0.45)
    prim = model.fit(new, dt=0.002)
    assert prim.observables == model.latent_dim + 7
    assert prim.K.shape == (prim.observables,) * 2
    assert prim.eigenvalues.dtype == np.complex128 and len(prim.eigenvalues) == prim.observables
    assert prim.spectral_radius < 1.0
    assert prim.spectral_radius == pytest.approx(np.abs(np.linalg.eigvals(prim.K)).max(), rel=1e-9)
    start = new[0] + 0.1
    y = prim.generate(start=start, steps=300)
    assert y.shape == (300, 7) and np.isfinite(y).all()
    np.testing.assert_array_equal(y[0], start)
    # Default length: the whole demo, T samples.
    assert prim.generate().shape == (120, 7)
    # A new 7-D goal is reached.
    goal = new[-1] + 0.2
    far = prim.generate(goal=goal, steps=2000)
    np.testing.assert_allclose(far[-1], goal, atol=1e-6)
    # Closed loop in 7-D.
    cmd = prim.step(new[0])
    assert cmd.shape == (7,) and np.isfinite(cmd).all()
    res = kdmp.eval(model, demos[:1] + [new], dt=0.002, names=["demo1", "new"])
    assert [d["train"] for d in res["demos"]] == [True, False]
    assert all(np.isfinite(d["single_pred"]) for d in res["demos"])


def test_same_seed_same_model_other_seed_other_model(demos2):
    kw = dict(delays=DELAYS, epochs=60, progress=False)
    a = kdmp.train(demos2, seed=11, **kw).fit(demos2[0])
    b = kdmp.train(demos2, seed=11, **kw).fit(demos2[0])
    c = kdmp.train(demos2, seed=12, **kw).fit(demos2[0])
    np.testing.assert_array_equal(a.K, b.K)
    np.testing.assert_array_equal(a.generate(steps=100), b.generate(steps=100))
    assert not np.array_equal(a.K, c.K)
    # The fit itself is deterministic (its noise is seeded by the demo's name).
    np.testing.assert_array_equal(a.K, kdmp.train(demos2, seed=11, **kw).fit(demos2[0]).K)


def test_training_releases_the_gil(demos2):
    ticks = 0
    done = threading.Event()

    def count():
        nonlocal ticks
        while not done.is_set():
            ticks += 1
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    try:
        started = time.perf_counter()
        kdmp.train(demos2, delays=DELAYS, epochs=600, seed=1, progress=False)
        seconds = time.perf_counter() - started
    finally:
        done.set()
        t.join()
    # With the GIL held the counter could not run at all during training.
    assert seconds > 0.2, f"training too short to tell ({seconds:.2f} s)"
    # (~1 tick per ms when free; the bound is loose for a loaded 2-core machine.)
    assert ticks > max(20, 0.05 * seconds / 0.001), (ticks, seconds)


def test_progress_goes_to_stderr(demos2, capsys):
    kdmp.train(demos2, delays=DELAYS, epochs=20, seed=1, progress=True)
    out, err = capsys.readouterr()
    assert out == ""
    assert "training on 2 demos" in err and "epoch 20/20" in err and "trained epochs 0 -> 20" in err


# Python's own SIGINT handler, installed explicitly: a process started in the background by a
# non-interactive shell (`cmd &`, as CI runners may) inherits SIGINT ignored, and Python then
# leaves it ignored, so Ctrl-C would never reach the training loop.
SCRIPT = """
import numpy as np, signal, sys, kdmp
signal.signal(signal.SIGINT, signal.default_int_handler)
sys.path.insert(0, {tests!r})
from conftest import reach
demos = [reach(2, 80, 0.0), reach(2, 80, 0.4)]
print("ready", flush=True)
kdmp.train(demos, delays=5, epochs=10_000_000, seed=5, progress=False, out={out!r})
"""


def interrupt(p, after):
    """Sends SIGINT to the training child `p` once `after()` returns, then waits for it (120 s);
    the child is killed if it is still running then, so that a failing test leaves no process
    training behind it."""
    after()
    p.send_signal(signal.SIGINT)
    try:
        return p.communicate(timeout=120)[1]
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_ctrl_c_writes_a_checkpoint_and_resume_continues_it(tmp_path, demos2):
    out = tmp_path / "model"
    tests = str(pathlib.Path(__file__).parent)
    p = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(SCRIPT.format(tests=tests, out=str(out)))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert p.stdout.readline().strip() == "ready"

    def model_directory_written():
        deadline = time.time() + 120
        while not (out / "kdmp.json").exists() and time.time() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)

    err = interrupt(p, model_directory_written)
    assert p.returncode != 0
    m = re.search(r"KeyboardInterrupt: interrupted at epoch (\d+): checkpoint (\S+) is complete", err)
    assert m, err
    epoch = int(m.group(1))
    assert epoch > 0 and pathlib.Path(m.group(2)) == out / "checkpoint.safetensors"
    assert (out / "checkpoint.safetensors").is_file()
    assert not (out / "model.safetensors").exists()
    with pytest.raises(ValueError, match="training has not finished"):
        kdmp.load(out)
    # Resuming to epoch + 30 equals an uninterrupted run of epoch + 30 epochs.
    total = epoch + 30
    resumed = kdmp.train(demos2, delays=5, epochs=total, seed=5, progress=False, out=out, resume=True)
    straight = kdmp.train(demos2, delays=5, epochs=total, seed=5, progress=False)
    np.testing.assert_array_equal(resumed.fit(demos2[1]).K, straight.fit(demos2[1]).K)
    with pytest.raises(ValueError, match="same demos"):
        kdmp.train(demos2[:1], delays=5, epochs=total + 1, seed=5, progress=False, out=out, resume=True)
    with pytest.raises(ValueError, match="already holds a model"):
        kdmp.train(demos2, delays=5, epochs=1, progress=False, out=out)


def test_interrupt_without_out_keeps_a_temporary_checkpoint(tmp_path):
    script = SCRIPT.replace(", out={out!r}", "")
    tests = str(pathlib.Path(__file__).parent)
    env = dict(os.environ, TMPDIR=str(tmp_path))
    p = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script.format(tests=tests))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    assert p.stdout.readline().strip() == "ready"
    err = interrupt(p, lambda: time.sleep(2.0))
    m = re.search(r"checkpoint (\S+) is complete; continue with kdmp.train\(.*out='([^']+)', resume=True\)", err)
    assert m, err
    assert pathlib.Path(m.group(1)).is_file()
    assert pathlib.Path(m.group(2)).parent == tmp_path
