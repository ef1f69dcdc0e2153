"""A dataset made of chosen trajectories of another (finished, unfinished or never generated):
one shard plus a manifest whose ``subset`` record names the source, its spec, the picks and each
trajectory's number in the source (``tools/subset_dataset.py``, ``tools/generate_split.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ropedreamer_core.data import manifest as manifest_io


def write_subset(
    out: Path,
    rope: dict,
    source: str,
    source_spec: dict,
    picks: list[str],
    original: list[int],
    states: np.ndarray,
    actions: np.ndarray,
    split: dict[str, list[int]],
    discarded: list[dict] | None = None,
    physics: list[dict] | None = None,
) -> dict:
    """Write ``states (n, T+1, L, 3)`` [m] and ``actions (n, T, 3)`` of source trajectories
    ``original`` (n numbers) to ``out`` as one dataset. The subset numbers its trajectories by
    position 0..n-1: ``split`` (positions per split name) and ``physics`` (each trajectory's
    physics draw, randomised sources only) use them; ``discarded`` (the picked trajectories'
    unstable attempts) keeps the source's numbers, as ``subset["trajectories"]`` does. The
    source's spec is part of the subset's own spec, so subsets of different sources never share
    a manifest hash. Returns the manifest."""
    if len(original) != len(states) or len(states) != len(actions):
        raise ValueError(f"{len(original)} trajectory numbers for {len(states)} states and {len(actions)} actions")
    if physics is not None and len(physics) != len(original):
        raise ValueError(f"{len(physics)} physics draws for {len(original)} trajectories")
    own_spec = {"subset_of": source, "source_spec": source_spec, "take": picks}
    manifest_io.prepare_directory(out, own_spec, rope)
    manifest_io.write_shard(
        out / manifest_io.shard_name(0), np.arange(len(original)), states, actions, discarded or [], physics
    )
    subset = {"source": source, "source_spec": source_spec, "take": picks, "trajectories": list(original)}
    manifest = manifest_io.finalize(out, own_spec, 1, rope, extra={"subset": subset})
    manifest["split"] = {name: list(positions) for name, positions in split.items()}
    manifest_io.write_manifest(out, manifest)
    return manifest
