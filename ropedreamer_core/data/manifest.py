"""On-disk dataset format: shards of arrays plus one JSON manifest.

``shard_NNNNN.npz`` holds ``indices (n,)`` int64 trajectory numbers, ``states (n, T+1, L, 3)``
float32 rope points [m], ``actions (n, T, 3)`` float32 ``[segment, dx_m, dy_m]`` and
``discarded`` (a JSON string listing trajectories regenerated after instability); a randomised
dataset's shards also hold ``physics`` (a JSON string: each trajectory's physics draw, in
``indices`` order).

``manifest.json`` keys: ``format``, ``format_version``, ``versions`` (ropedreamer, mujoco, numpy),
``rope`` (``n_segments``, ``link_length_m``), ``spec`` (what produced the data: the generation
spec, or the bags it was replayed from), ``shards`` (file names in trajectory order), ``split``
(trajectory numbers of ``train``/``val``/``test``, 80/10/10 by trajectory, seeded), ``discarded``,
``physics`` (randomised datasets only: ``{"trajectory": k, "scene.joint_stiffness": ...}`` per
trajectory) and ``complete`` (false while a generation is unfinished).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

FORMAT = "ropedreamer-dataset"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SPLIT_FRACTIONS = {"train": 0.8, "val": 0.1, "test": 0.1}
_SPLIT_STREAM = 0x5B1  # separates the split's random stream from the trajectories'


def shard_name(shard: int) -> str:
    return f"shard_{shard:05d}.npz"


def _atomic_write_bytes(path: Path, payload: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(payload)
    os.replace(tmp, path)


def write_shard(
    path: Path,
    indices: np.ndarray,
    states: np.ndarray,
    actions: np.ndarray,
    discarded: list[dict],
    physics: list[dict] | None = None,
) -> None:
    """Write one shard atomically (a temporary file renamed into place); ``physics``: each
    trajectory's physics draw, for randomised datasets."""
    tmp = path.with_name(path.name + ".tmp.npz")
    extra = {} if physics is None else {"physics": np.array(json.dumps(physics))}
    np.savez(
        tmp,
        indices=indices,
        states=states.astype(np.float32),
        actions=actions.astype(np.float32),
        discarded=np.array(json.dumps(discarded)),
        **extra,
    )
    os.replace(tmp, path)


def read_shard(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as shard:
        return {key: shard[key] for key in shard.files}


def write_manifest(directory: Path, manifest: dict) -> None:
    _atomic_write_bytes(directory / MANIFEST, (json.dumps(manifest, indent=1) + "\n").encode())


def read_manifest(directory: str | os.PathLike) -> dict:
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{directory} is not a dataset: no {MANIFEST}")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not valid JSON: {error}") from None
    if manifest.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} has format version {manifest.get('format_version')}, this code reads {FORMAT_VERSION}"
        )
    return manifest


def manifest_hash(manifest: dict) -> str:
    """Short content hash of a dataset (its spec, shards and split) for checkpoints to cite."""
    key = {k: manifest[k] for k in ("rope", "spec", "shards", "split")}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def split_indices(n_trajectories: int, seed: int) -> dict[str, list[int]]:
    """Seeded 80/10/10 split by trajectory; val and test get at least one each when n >= 3."""
    order = np.random.default_rng([seed, _SPLIT_STREAM]).permutation(n_trajectories)
    if n_trajectories >= 3:
        n_val = max(1, round(SPLIT_FRACTIONS["val"] * n_trajectories))
        n_test = max(1, round(SPLIT_FRACTIONS["test"] * n_trajectories))
    else:
        n_val = n_test = 0
    n_train = n_trajectories - n_val - n_test
    parts = {"train": order[:n_train], "val": order[n_train : n_train + n_val], "test": order[n_train + n_val :]}
    return {name: sorted(int(i) for i in part) for name, part in parts.items()}


def _versions() -> dict[str, str]:
    import mujoco

    from ropedreamer_core import __version__

    return {"ropedreamer": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__}


def rope_record(n_segments: int, link_length_m: float) -> dict:
    """The manifest's ``rope`` record."""
    return {"n_segments": int(n_segments), "link_length_m": float(link_length_m)}


def new_manifest(spec: dict, rope: dict) -> dict:
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "versions": _versions(),
        "rope": rope,
        "spec": spec,
        "complete": False,
    }


def prepare_directory(directory: Path, spec: dict, rope: dict) -> None:
    """Create ``directory`` for a dataset of ``spec`` on ``rope`` (:func:`rope_record`), or check
    that its unfinished/finished dataset has the same ``spec``."""
    directory.mkdir(parents=True, exist_ok=True)
    if not os.access(directory, os.W_OK):
        raise PermissionError(f"cannot write to {directory}")
    path = directory / MANIFEST
    if path.exists():
        existing = read_manifest(directory)
        if existing["spec"] != spec:
            differing = sorted(k for k in set(spec) | set(existing["spec"]) if spec.get(k) != existing["spec"].get(k))
            raise ValueError(
                f"{directory} holds a dataset made with other settings (differs in: {', '.join(differing)}); "
                "use another --out directory"
            )
        return
    write_manifest(directory, new_manifest(spec, rope))


def finalize(directory: Path, spec: dict, n_shards: int, rope: dict, extra: dict | None = None) -> dict:
    """Check every shard is there, gather the discards, write the split and mark complete;
    ``extra`` adds records of the data's origin (e.g. ``replay`` for bag2data)."""
    names = [shard_name(s) for s in range(n_shards)]
    missing = [n for n in names if not (directory / n).exists()]
    if missing:
        raise RuntimeError(f"{len(missing)} shards missing in {directory}, e.g. {missing[0]}")
    discarded, physics, n_trajectories = [], [], 0
    for name in names:
        shard = read_shard(directory / name)
        discarded.extend(json.loads(str(shard["discarded"])))
        if "physics" in shard:
            draws = json.loads(str(shard["physics"]))
            physics.extend({"trajectory": int(k), **draw} for k, draw in zip(shard["indices"], draws))
        n_trajectories += len(shard["indices"])
    manifest = new_manifest(spec, rope)
    manifest.update(extra or {})
    if physics:
        manifest["physics"] = physics
    manifest.update(
        shards=names,
        n_trajectories=n_trajectories,
        split=split_indices(n_trajectories, int(spec.get("seed", 0))),
        discarded=discarded,
        complete=True,
    )
    write_manifest(directory, manifest)
    return manifest
