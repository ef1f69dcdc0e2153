"""Simulate one split of a dataset without generating the rest, e.g. the shipped data's test split.

The test split of ``ropedreamer generate --trajectories 2000 --seed 1`` (the shipped checkpoint's
data) takes a tenth of the whole generation's time; it is written as a dataset whose test split
holds all of it (``--split val``: its validation split, and so on).

Trajectory k of a spec depends only on the spec and k (:mod:`ropedreamer_core.data.shards`) and
the split only on the trajectory count and seed (:func:`~ropedreamer_core.data.manifest.split_indices`),
so these are the trajectories the full generation tests on. The spec, the split and the
original trajectory numbers are recorded under the new manifest's ``subset``::

    .venv/bin/python tools/generate_split.py --trajectories 2000 --seed 1 --split test \\
        --out data/ds2000_test --workers 2
    ropedreamer evaluate --data data/ds2000_test --split test ...
"""

from __future__ import annotations

import argparse
import multiprocessing
from pathlib import Path

import numpy as np

from ropedreamer_core.data import manifest as manifest_io
from ropedreamer_core.data.shards import GenerationSpec, simulate_trajectory
from ropedreamer_core.data.subset import write_subset
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.settings import add_arguments, build, given


def _simulate(task: tuple[GenerationSpec, int]) -> tuple:
    trajectory, discarded, physics = simulate_trajectory(*task)
    return trajectory.states, trajectory.actions, discarded, physics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=("train", "val", "test"), default="test", help="split to simulate")
    parser.add_argument("--first", type=int, help="only the first K trajectories of the split (trajectory order)")
    parser.add_argument("--out", type=Path, required=True, help="new dataset directory")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    add_arguments(parser, GenerationSpec)
    args = parser.parse_args()
    spec = build(GenerationSpec, given(args, GenerationSpec))
    wanted = manifest_io.split_indices(spec.n_trajectories, spec.seed)[args.split][: args.first]
    if not wanted:
        raise SystemExit(f"the {args.split} split of {spec.n_trajectories} trajectories is empty")
    if (args.out / manifest_io.MANIFEST).exists():
        raise SystemExit(f"{args.out} already holds a dataset; use another --out directory")
    tasks = [(spec, index) for index in wanted]
    bar = progress_bar("simulate", "traj")
    results = []
    with multiprocessing.get_context("spawn").Pool(max(1, min(args.workers, len(tasks)))) as pool:
        for result in pool.imap(_simulate, tasks):
            results.append(result)
            bar(len(results), len(tasks))
    states, actions, discarded, physics = zip(*results)
    rope = manifest_io.rope_record(spec.scene.n_segments, spec.scene.link_length_m)
    picks = [args.split] if args.first is None else [f"{args.split}:0:{args.first}"]
    positions = {"train": [], "val": [], "test": [], args.split: list(range(len(wanted)))}
    write_subset(
        args.out,
        rope,
        f"generate --trajectories {spec.n_trajectories} --seed {spec.seed}"
        + (" --randomize" if spec.randomize else ""),
        spec.to_dict(),
        picks,
        wanted,
        np.stack(states),
        np.stack(actions),
        positions,
        discarded=[d for ds in discarded for d in ds],
        physics=list(physics) if spec.randomize else None,
    )
    print(f"{len(wanted)} trajectories of the {args.split} split written to {args.out}")


if __name__ == "__main__":
    main()
