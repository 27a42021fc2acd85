"""Marching tetrahedra (fistd) against scikit-image's marching cubes at 64^3 and 128^3.

Run: env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/bench_marching_cubes.py
"""

import time

import numpy as np
from fistd.surface import marching_cubes
from skimage.measure import marching_cubes as sk_mc


def best(f, repeat=5):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def main() -> None:
    print("| grid | field | fistd (ms) | faces | scikit-image (ms) | faces | ratio skimage/fistd |")
    print("|---|---|---|---|---|---|---|")
    for n in (64, 128):
        g = np.linspace(-1, 1, n)
        h = g[1] - g[0]
        X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
        fields = {
            "sphere": 0.7 - np.sqrt(X**2 + Y**2 + Z**2),
            "torus": 0.25 - np.sqrt((np.sqrt(X**2 + Y**2) - 0.6) ** 2 + Z**2),
        }
        for name, vol in fields.items():
            t1, m = best(lambda vol=vol, h=h: marching_cubes(vol, 0.0, spacing=h, origin=-1.0))
            t2, s = best(lambda vol=vol, h=h: sk_mc(vol, 0.0, spacing=(h, h, h)))
            cells = f"{1e3 * t1:.1f} | {len(m.faces)} | {1e3 * t2:.1f} | {len(s[1])} | {t2 / t1:.2f}"
            print(f"| {n}^3 | {name} | {cells} |")


if __name__ == "__main__":
    main()
