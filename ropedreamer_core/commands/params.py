"""``ropedreamer params``: parameter counts of the model sizes beside the paper's."""

from __future__ import annotations

import argparse

from ropedreamer_core.models.registry import MODEL_NAMES
from ropedreamer_core.settings import add_arguments
from ropedreamer_core.sim.scene import RopeSceneConfig


def add_parser(sub) -> None:
    p = sub.add_parser("params", help="parameter counts of the model sizes beside the paper's")
    p.add_argument(
        "--models",
        nargs="+",
        default=[n for n in MODEL_NAMES if "tiny" not in n and "-det-" not in n],
        choices=MODEL_NAMES,
        metavar="MODEL",
    )
    add_arguments(p, RopeSceneConfig, only=("n_segments",))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.models.registry import build_model, model_config, paper_parameters, parameter_count

    papers_rope = args.n_segments == RopeSceneConfig.n_segments  # the paper counted its own scene's models
    print("| model | parameters | paper | difference |")
    print("|---|---|---|---|")
    for name in args.models:
        count = parameter_count(build_model(model_config(name, args.n_segments)))
        paper = paper_parameters(name)
        paper_text = f"{paper / 1e6:.2f}M" if paper and papers_rope else "-"
        diff = f"{100 * (count / paper - 1):+.1f}%" if paper and papers_rope else "-"
        print(f"| {name} | {count / 1e6:.2f}M | {paper_text} | {diff} |")
