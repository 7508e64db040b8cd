"""Measures the Python crossing: `Primitive.generate` of 1000 samples and `Primitive.step`
from Python against the same calls timed inside Rust (`kdmp._kdmp._time_generate` /
`_time_step`: no crossing, no numpy array), and the import time.

    python crates/kdmp-py/bench/generate.py        # after installing the package

Targets: generate within 1.5x of the Rust figure; `import kdmp` under 0.2 s.
"""

import statistics
import subprocess
import sys
import time
import timeit

import numpy as np

import kdmp
from kdmp import _kdmp


def median_us(xs):
    return 1e6 * statistics.median(xs)


def python_times(f, reps):
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return out


def main():
    reps = 2000
    s = np.linspace(0.0, 1.0, 100)[:, None]
    k = np.arange(1, 8)[None, :]
    demos = [(1 - (3 * s**2 - 2 * s**3)) * np.cos(0.7 * k + p) + 0.3 * np.sin(np.pi * s) * np.sin(1.3 * k + p)
             for p in (0.0, 0.4)]
    for n in (2, 7):
        ds = [d[:, :n].copy() for d in demos]
        model = kdmp.train(ds, delays=20, epochs=300, seed=1, progress=False, dt=0.01)
        prim = model.fit(ds[0], dt=0.01)
        prim.generate(steps=1000)
        rust = median_us(_kdmp._time_generate(prim, 1000, reps))
        py = median_us(python_times(lambda: prim.generate(steps=1000), reps))
        print(f"generate 1000 samples, n = {n}, d = 20 (p = {prim.observables}): "
              f"Rust {rust:.1f} us, Python {py:.1f} us, ratio {py / rust:.3f}")
        rust_s = median_us(_kdmp._time_step(prim, reps))
        prim.reset()
        x = prim.start
        def one():
            nonlocal x
            x = prim.step(x)
        py_s = median_us(python_times(one, reps))
        print(f"step, n = {n}, d = 20: Rust {rust_s:.2f} us, Python {py_s:.2f} us, "
              f"ratio {py_s / rust_s:.3f}")
    cold = []
    for _ in range(5):
        out = subprocess.run([sys.executable, "-X", "importtime", "-c", "import kdmp"],
                             capture_output=True, text=True, check=True).stderr
        cold.append(int(out.strip().splitlines()[-1].split("|")[1]) / 1e6)
    wall = []
    for _ in range(5):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import kdmp"], check=True)
        wall.append(time.perf_counter() - t)
    base = []
    for _ in range(5):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        base.append(time.perf_counter() - t)
    print(f"import kdmp: {statistics.median(cold):.3f} s (-X importtime, cumulative); "
          f"python -c 'import kdmp' {statistics.median(wall):.3f} s wall vs "
          f"python -c pass {statistics.median(base):.3f} s")


if __name__ == "__main__":
    main()
