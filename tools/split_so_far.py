"""The trajectories of one split that an unfinished generation has finished, as a dataset.

A 2,000-trajectory generation takes hours; its split is fixed by its spec from the start
(:func:`~ropedreamer_core.data.manifest.split_indices`), so the test trajectories among its
finished shards are the very ones the finished dataset will test on. This writes them as a
complete dataset whose ``test`` split holds them all (train and val empty), with the source
directory, its spec and the original trajectory numbers recorded under ``subset``:

    .venv/bin/python tools/split_so_far.py data/ds2000 test data/ds2000_test_so_far
    ropedreamer evaluate --data data/ds2000_test_so_far --split test ...
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ropedreamer_core.data import manifest as manifest_io


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path, help="a dataset directory, finished or not")
    parser.add_argument("split", choices=("train", "val", "test"))
    parser.add_argument("out", type=Path, help="new dataset directory")
    args = parser.parse_args()
    source = manifest_io.read_manifest(args.source)
    spec = source["spec"]
    wanted = set(manifest_io.split_indices(int(spec["n_trajectories"]), int(spec.get("seed", 0)))[args.split])
    states, actions, original = [], [], []
    for path in sorted(args.source.glob("shard_*[0-9].npz")):
        shard = manifest_io.read_shard(path)
        for row, index in enumerate(shard["indices"]):
            if int(index) in wanted:
                states.append(shard["states"][row])
                actions.append(shard["actions"][row])
                original.append(int(index))
    if not original:
        raise SystemExit(f"{args.source} has no finished {args.split} trajectories yet")
    manifest_io.prepare_directory(args.out, {"subset_of": str(args.source), "split": args.split}, source["rope"])
    n = len(original)
    manifest_io.write_shard(args.out / manifest_io.shard_name(0), np.arange(n), np.stack(states), np.stack(actions), [])
    subset = {"source": str(args.source), "source_spec": spec, "split": args.split, "trajectories": original}
    manifest = manifest_io.finalize(
        args.out, {"subset_of": str(args.source), "split": args.split}, 1, source["rope"], extra={"subset": subset}
    )
    manifest["split"] = {"train": [], "val": [], "test": list(range(n))}
    manifest_io.write_manifest(args.out, manifest)
    print(f"{n} of the {len(wanted)} {args.split} trajectories of {args.source} written to {args.out}")


if __name__ == "__main__":
    main()
