"""How far the perception front end's model rope lies from the true rope, by point count, noise
and tracker spacing: a table for docs/noise.md.

Each true rope of a dataset (every 7th state of every trajectory, at most ``--ropes``) is seen as a
tracker would see it: N points along the rope, spaced evenly or from 0.5 to 1.5 link lengths
(``ramp``), with Gaussian noise of σ per axis; :func:`~ropedreamer_core.perception.resample_rope`
brings it back to the model's L points. Printed: the RMSE [mm] of those points against the true
rope, and how many ropes were refused::

    .venv/bin/python tools/resample_accuracy.py data/noise8
"""

from __future__ import annotations

import argparse

import numpy as np

from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.perception import resample_rope

SPACINGS = ("even", "ramp")


def tracker_points(rope: np.ndarray, n_points: int, spacing: str) -> np.ndarray:
    """``n_points`` points ``(N, 3)`` [m] along the true ``rope (L, 3)``, from end to end."""
    if spacing == "even":
        along = np.linspace(0.0, 1.0, n_points)
    else:  # each gap from 0.5 to 1.5 times the mean gap, growing along the rope
        along = np.concatenate([[0.0], np.cumsum(np.linspace(0.5, 1.5, n_points - 1))])
        along /= along[-1]
    index = along * (len(rope) - 1)
    return np.stack([np.interp(index, np.arange(len(rope)), rope[:, axis]) for axis in range(3)], axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", help="a dataset directory (its true ropes)")
    parser.add_argument("--points", type=int, nargs="+", default=[70, 36, 24], help="tracker point counts N")
    parser.add_argument("--sigmas-mm", type=float, nargs="+", default=[0.0, 2.0, 5.0], help="noise σ per axis [mm]")
    parser.add_argument("--ropes", type=int, default=120, help="at most this many true ropes (default 120)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    dataset = load_dataset(args.data)
    ropes = dataset.states[:, ::7].reshape(-1, dataset.n_segments, 3).astype(np.float64)[: args.ropes]
    rng = np.random.default_rng(args.seed)
    print(f"{len(ropes)} true ropes of {args.data}; RMSE [mm] of the resampled model rope (refused)")
    print("| spacing | N | " + " | ".join(f"σ = {s:g} mm" for s in args.sigmas_mm) + " |")
    print("|---|---|" + "---|" * len(args.sigmas_mm))
    for spacing in SPACINGS:
        for n_points in args.points:
            cells = []
            for sigma in args.sigmas_mm:
                errors, refused = [], 0
                for rope in ropes:
                    seen = tracker_points(rope, n_points, spacing) + 1e-3 * sigma * rng.standard_normal((n_points, 3))
                    try:
                        model_rope = resample_rope(seen, dataset.n_segments, dataset.link_length_m)
                    except ValueError:
                        refused += 1
                        continue
                    errors.append(1e3 * np.sqrt(((model_rope - rope) ** 2).sum(-1).mean()))
                cells.append(f"{np.mean(errors):.2f} ({refused})" if errors else f"- ({refused})")
            print(f"| {spacing} | {n_points} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
