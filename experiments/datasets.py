"""Datasets shared by the experiment scripts."""

import numpy as np


def made_up_gestures(seed: int = 0, g: int = 8, r: int = 10, n: int = 100) -> np.ndarray:
    """Smooth 4-angle paths (degrees) rising from and returning to rest, with noise;
    shape (g, r, n, 4). A stand-in until the arm simulator is there."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)
    bump = np.sin(np.pi * t) ** 2
    x = np.empty((g, r, n, 4))
    for gi in range(g):
        peak = rng.uniform(-90, 120, 4)
        wiggle = rng.uniform(5, 25, 4)
        freq = rng.uniform(1, 3, 4)
        for ri in range(r):
            warp = t + 0.03 * rng.normal() * np.sin(np.pi * t)
            path = peak * np.sin(np.pi * warp)[:, None] ** 2 + wiggle * np.sin(
                2 * np.pi * freq * warp[:, None]) * bump[:, None]
            x[gi, ri] = path + rng.normal(scale=2.0, size=4) * bump[:, None] + rng.normal(
                scale=0.5, size=(n, 4))
    return x


def default_gestures() -> tuple[np.ndarray, list[str]]:
    """The default experiment data: (G, R, N, 4) degrees and gesture names."""
    x = made_up_gestures()
    return x, [f"made-up {i + 1}" for i in range(x.shape[0])]
