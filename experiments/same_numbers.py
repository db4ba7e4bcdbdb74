"""Same numbers before and after a refactor: every placement method and boundary on fixed
gestures, written as one .npz, and compared with an earlier one.

    python experiments/same_numbers.py OUT.npz [BASE.npz]

Runs greedy, local, gradient and exhaustive with both boundaries on 6 fixed random
gestures (8 repetitions, N = 40 samples, D = 4 angles; K = 8, K = 4 for exhaustive), plus
the statistics, the density and a threshold run, through the public API with string
methods only (so the script runs on old and new code alike). With BASE it compares every
array: integer arrays equal, floats within 1e-12 (NaN where NaN), prints the count, and
exits with status 1 on any difference.
"""

import sys

import numpy as np

import gesture_prims as gp

FIELDS = (
    "indices",
    "times",
    "error_curve",
    "n_used",
    "indices_per_k",
    "times_per_k",
    "solver_result",
    "kept_start",
)


def fingerprint() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    g, r, n, d = 6, 8, 40, 4
    t = np.linspace(0, 1, n)
    freq = rng.uniform(0.5, 2, (g, 1, 1, d))
    phase = rng.uniform(0, 6, (g, 1, 1, d))
    x = 40 * np.sin(2 * np.pi * freq * t[None, None, :, None] + phase)
    x = x + rng.normal(0, 3, (g, r, n, d))
    out = {}
    st = gp.trajectory_stats(x)
    out["mean"], out["cov"] = np.asarray(st.mean), np.asarray(st.cov)
    beta = np.asarray(gp.density_weights(st.cov, kind="det"))
    out["beta_det"] = beta
    for method in ("greedy", "local", "gradient", "exhaustive"):
        for boundary in ("natural", "not-a-knot"):
            k = 4 if method == "exhaustive" else 8
            res = gp.find_primitives(
                st.mean, beta, n_primitives=k, method=method, boundary=boundary
            )
            for f in FIELDS:
                out[f"{method}_{boundary}_{f}"] = np.asarray(getattr(res, f))
    threshold = float(np.nanmedian(out["local_natural_error_curve"][:, 4]))
    res = gp.find_primitives(st.mean, beta, n_primitives=8, method="local", threshold=threshold)
    out["thresh_indices"], out["thresh_n_used"] = np.asarray(res.indices), np.asarray(res.n_used)
    return out


def compare(out: dict[str, np.ndarray], base_path: str) -> int:
    base = np.load(base_path, allow_pickle=False)
    bad = 0
    for key in base.files:
        a, b = base[key], out[key]
        if a.dtype.kind in "iub":
            same = np.array_equal(a, b)
        else:
            same = np.allclose(a, b, rtol=0, atol=1e-12, equal_nan=True)
        if not same:
            bad += 1
            print("DIFF", key, np.nanmax(np.abs(a.astype(float) - b.astype(float))))
    print(f"{len(base.files) - bad}/{len(base.files)} identical")
    return bad


def main() -> None:
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__.splitlines()[3].strip())
    out = fingerprint()
    np.savez(sys.argv[1], **out)
    if len(sys.argv) == 3 and compare(out, sys.argv[2]):
        sys.exit(1)


if __name__ == "__main__":
    main()
