"""Chosen trajectories of a dataset, finished or not, as a dataset whose test split holds them all
(``--as val``: its validation split, e.g. to calibrate on; ``--as own``: each keeps the split the
source's spec gives it, e.g. to train on the finished part of a generation).

``--take NAME[:START:STOP]`` picks split NAME (``train``, ``val``, ``test``) of the source's
spec, or the slice START:STOP of it (in trajectory order); repeatable. Two uses:

- the test trajectories an unfinished generation has finished so far: its split is fixed by its
  spec from the start (:func:`~ropedreamer_core.data.manifest.split_indices`), so they are the
  very ones the finished dataset will test on;
- a larger held-out set of a small dataset: its test split and the training trajectories an
  adaptation run did not use (``--take test --take train:40:80`` beside ``train
  --train-trajectories 40``);
- the finished part of a long generation, to train on while it goes on (``--take train --take
  val --take test --as own``): the same trajectories stay in the same splits when it finishes.

The source directory, its spec, the picks and the original trajectory numbers are recorded under
the new manifest's ``subset``; with ``--as test`` or ``val`` the other splits are empty::

    .venv/bin/python tools/subset_dataset.py data/ds2000 data/ds2000_test_so_far --take test
    ropedreamer evaluate --data data/ds2000_test_so_far --split test ...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ropedreamer_core.data import manifest as manifest_io
from ropedreamer_core.data.subset import write_subset


def picked(split: dict[str, list[int]], take: str) -> list[int]:
    """Trajectory numbers of one ``--take`` (``test``, ``train:40:80``)."""
    name, *bounds = take.split(":")
    if name not in split or len(bounds) not in (0, 2):
        raise SystemExit(f"--take must be train, val or test, optionally with :START:STOP; got {take!r}")
    chosen = split[name]
    return chosen[int(bounds[0]) : int(bounds[1])] if bounds else chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path, help="a dataset directory, finished or not")
    parser.add_argument("out", type=Path, help="new dataset directory")
    parser.add_argument("--take", action="append", required=True, help="split[:start:stop] to take (repeatable)")
    parser.add_argument(
        "--as",
        dest="role",
        choices=("test", "val", "own"),
        default="test",
        help="the split that holds them (own: the split of the source's spec)",
    )
    args = parser.parse_args()
    source = manifest_io.read_manifest(args.source)
    spec = source["spec"]
    split = manifest_io.split_indices(int(spec["n_trajectories"]), int(spec.get("seed", 0)))
    wanted = sorted({index for take in args.take for index in picked(split, take)})
    states, actions, original, physics, discarded = [], [], [], [], []
    for path in sorted(args.source.glob("shard_*[0-9].npz")):
        shard = manifest_io.read_shard(path)
        discarded += [entry for entry in json.loads(str(shard["discarded"])) if entry["trajectory"] in wanted]
        draws = json.loads(str(shard["physics"])) if "physics" in shard else None
        for row, index in enumerate(shard["indices"]):
            if int(index) in wanted:
                states.append(shard["states"][row])
                actions.append(shard["actions"][row])
                original.append(int(index))
                if draws is not None:
                    physics.append(draws[row])
    if not original:
        raise SystemExit(f"{args.source} has no finished trajectories of {', '.join(args.take)} yet")
    if args.role == "own":
        members = {name: set(indices) for name, indices in split.items()}
        positions = {name: [k for k, index in enumerate(original) if index in members[name]] for name in split}
    else:
        positions = {"train": [], "val": [], "test": [], args.role: list(range(len(original)))}
    write_subset(
        args.out,
        source["rope"],
        str(args.source),
        spec,
        args.take,
        original,
        np.stack(states),
        np.stack(actions),
        positions,
        discarded=discarded,
        physics=physics or None,
    )
    n = len(original)
    print(f"{n} of the {len(wanted)} trajectories of {', '.join(args.take)} in {args.source} written to {args.out}")


if __name__ == "__main__":
    main()
