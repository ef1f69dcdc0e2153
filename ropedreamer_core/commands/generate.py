"""``ropedreamer generate``: simulate a dataset of random pick-and-place trajectories."""

from __future__ import annotations

import argparse
import dataclasses

from ropedreamer_core.commands.common import CliError, positive_int
from ropedreamer_core.data.shards import GenerationSpec
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.settings import add_arguments, build, given
from ropedreamer_core.sim.randomization import apply_physics, parse_override


def add_parser(sub) -> None:
    p = sub.add_parser("generate", help="simulate a dataset of random pick-and-place trajectories")
    p.add_argument("--out", required=True, help="output directory (re-run the same command to resume)")
    p.add_argument(
        "--workers", type=positive_int, default=1, help="worker processes, or CPUs of a local Ray cluster (default 1)"
    )
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool on this machine (default); ray: one Ray task per shard",
    )
    p.add_argument("--address", help="Ray cluster to join (host:port of `ray start --head`; default: start one)")
    add_arguments(p, GenerationSpec)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PART.FIELD=VALUE",
        help="change one field of the scene or the motion for the whole dataset, e.g. "
        "scene.floor_friction=0.4 (an other world; repeatable; docs/randomization.md)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.data.generate import generate_dataset

    if args.address and args.backend != "ray":
        raise CliError("--address needs --backend ray")
    spec = build(GenerationSpec, given(args, GenerationSpec))
    try:
        scene, motion = apply_physics(spec.scene, spec.motion, dict(parse_override(text) for text in args.set))
    except ValueError as error:
        raise CliError(f"--set: {error}") from None
    spec = dataclasses.replace(spec, scene=scene, motion=motion)
    manifest = generate_dataset(
        spec,
        args.out,
        workers=args.workers,
        progress=progress_bar("generate", "traj"),
        backend=args.backend,
        address=args.address,
    )
    split = {k: len(v) for k, v in manifest["split"].items()}
    print(
        f"wrote {manifest['n_trajectories']} trajectories x {spec.n_actions} actions to {args.out} "
        f"(split {split}, {len(manifest['discarded'])} unstable attempts regenerated)"
    )
