"""``ropedreamer``: the command-line front door of the core library.

Every subcommand has ``--help``. Bad arguments and bad input end with one line on stderr
(``ropedreamer <command>: error: ...``) and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Sequence

from ropedreamer_core.progress import progress_bar

EXIT_USAGE = 2
EXIT_FAILURE = 1


class CliError(Exception):
    """An error the user can fix; printed as one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line instead of usage + message
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _size_and_checkpoint(text: str) -> tuple[int, str]:
    """``N=PATH`` -> ``(N, PATH)``."""
    size, sep, path = text.partition("=")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"expected N=CHECKPOINT, got {text!r}")
    return _positive_int(size), path


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _segments(text: str) -> int:
    from ropedreamer_core.sim.scene import MIN_SEGMENTS

    value = _positive_int(text)
    if value < MIN_SEGMENTS:
        raise argparse.ArgumentTypeError(f"a rope needs at least {MIN_SEGMENTS} segments, got {value}")
    return value


def _add_joints_argument(parser: argparse.ArgumentParser) -> None:
    """``--joints`` of the rope scene (checked by RopeSceneConfig, so that --help needs no MuJoCo)."""
    parser.add_argument(
        "--joints",
        default="ball",
        help="ball: the paper's scene (default); universal: no twist, about 2x faster, not the paper's scene "
        "(README: Speed and fidelity)",
    )


# ---------------------------------------------------------------------------------- commands
def _cmd_generate(args: argparse.Namespace) -> None:
    import dataclasses

    from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
    from ropedreamer_core.sim.scene import RopeSceneConfig

    scene = dataclasses.replace(RopeSceneConfig(), n_segments=args.segments, joints=args.joints)
    spec = GenerationSpec(
        n_trajectories=args.trajectories,
        n_actions=args.actions,
        seed=args.seed,
        shard_size=args.shard_size,
        scene=scene,
    )
    if args.address and args.backend != "ray":
        raise CliError("--address needs --backend ray")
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


def _cmd_dataset_info(args: argparse.Namespace) -> None:
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.data.stats import crossing_statistics

    dataset = load_dataset(args.data)
    stats = crossing_statistics(dataset.states, after_step=args.after_step)
    print(
        f"{args.data}: {dataset.states.shape[0]} trajectories x "
        f"{dataset.actions.shape[1]} actions, L={dataset.n_segments}"
    )
    print(
        f"states after step {args.after_step} with >= 1 crossing: {100 * stats['share_with_crossing']:.1f}% "
        f"(per trajectory: min {100 * stats['per_trajectory_share_min']:.0f}%, "
        f"median {100 * stats['per_trajectory_share_median']:.0f}%, max {100 * stats['per_trajectory_share_max']:.0f}%)"
    )
    print("crossings per state: " + ", ".join(f"{k}: {v}" for k, v in stats["count_histogram"].items()))
    if args.json:
        Path(args.json).write_text(json.dumps(stats, indent=1) + "\n")


def _cmd_bench_sim(args: argparse.Namespace) -> None:
    from ropedreamer_core.sim.bench import VARIANTS, benchmark_simulator, machine_description

    variants = VARIANTS if args.compare else {"default": VARIANTS["default"]}
    results = benchmark_simulator(
        n_actions=args.actions, seed=args.seed, variants=variants, reference=not args.no_reference, progress=True
    )
    summaries = {name: result.summary() for name, result in results.items()}
    base = summaries["default"]["wall_s_per_action_median"]
    print(f"machine: {machine_description()}; one process, the same {args.actions} actions for every row")
    print(
        "| simulator | wall s/action (median) | vs default | steps/action (motion + settle) | ms/step "
        "| deviation mm (mean) | deviation mm (max) | time in solver / position / advance / python |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, r in summaries.items():
        print(
            f"| {name} | {r['wall_s_per_action_median']:.3f} | {r['wall_s_per_action_median'] / base:.2f}x | "
            f"{r['steps_per_action_median']:.0f} ({r['motion_steps_per_action_median']:.0f} + "
            f"{r['settle_steps_per_action_median']:.0f}) | {r['ms_per_step']:.2f} | "
            f"{r['deviation_mm_mean']:.2f} | {r['deviation_mm_max']:.2f} | "
            f"{100 * r['share_constraint']:.0f}% / {100 * r['share_position']:.0f}% / "
            f"{100 * r['share_advance']:.0f}% / {100 * r['share_python']:.0f}% |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(summaries, indent=1) + "\n")


def _cmd_bench_generate(args: argparse.Namespace) -> None:
    from ropedreamer_core.data.generate import GenerationSpec
    from ropedreamer_core.pipelines.generation_throughput import format_table, measure_throughput
    from ropedreamer_core.sim.bench import machine_description
    from ropedreamer_core.sim.scene import RopeSceneConfig

    spec = GenerationSpec(
        n_trajectories=args.trajectories,
        n_actions=args.actions,
        seed=args.seed,
        shard_size=1,
        scene=RopeSceneConfig(n_segments=args.segments, joints=args.joints),
    )
    result = measure_throughput(spec, args.out, workers=args.workers)
    print(f"machine: {machine_description()}")
    print(format_table(result), end="")
    print(f"throughput.json and throughput.md in {args.out}")


def _cmd_train(args: argparse.Namespace) -> None:
    import os

    from ropedreamer_core.training.distributed import launched_by_torchrun
    from ropedreamer_core.training.trainer import PRESETS, TrainConfig, train

    chosen = {
        "model": args.model,
        "epochs": args.epochs,
        "batch_size": args.batch_size,
        "lr": args.lr,
        "lr_schedule": args.lr_schedule,
        "warmup_steps": args.warmup_steps,
        "window": args.window,
        "patience": args.patience,
        "seed": args.seed,
        "max_batches_per_epoch": args.max_batches,
        "loss_space": args.loss_space,
        "pred_horizon": args.pred_horizon,
        "direction_loss_weight": args.direction_loss_weight,
        "frame": args.frame,
        "mirror": args.mirror,
        "reverse": args.reverse,
        "train_trajectories": args.train_trajectories,
        "init": args.init,
        "precision": args.precision,
        "max_minutes": args.max_minutes,
    }
    config = TrainConfig(**{**PRESETS[args.preset], **{k: v for k, v in chosen.items() if v is not None}})
    if launched_by_torchrun() and int(os.environ["WORLD_SIZE"]) > 1 and not args.distributed:
        raise CliError(f"started by torchrun as {os.environ['WORLD_SIZE']} processes: add --distributed")
    bar = progress_bar("train", "batch")
    record = train(args.data, args.out, config, device=args.device, progress=bar, distributed=args.distributed)
    bar.close()
    history = record["history"]
    if history and int(os.environ.get("RANK", "0")) == 0:
        best = min(history, key=lambda row: row["val_loss"])
        print(
            f"{args.out}: {record['finished'] or 'stopped'}; best validation loss {best['val_loss']:.4g} at epoch "
            f"{best['epoch']} (best.pt), {sum(r['seconds'] for r in history):.0f} s training, metrics in metrics.csv"
        )


def _cmd_params(args: argparse.Namespace) -> None:
    from ropedreamer_core.models.registry import build_model, model_config, paper_parameters, parameter_count

    print("| model | parameters | paper | difference |")
    print("|---|---|---|---|")
    for name in args.models:
        count = parameter_count(build_model(model_config(name, args.segments)))
        paper = paper_parameters(name)
        paper_text = f"{paper / 1e6:.2f}M" if paper and args.segments == 70 else "-"
        diff = f"{100 * (count / paper - 1):+.1f}%" if paper and args.segments == 70 else "-"
        print(f"| {name} | {count / 1e6:.2f}M | {paper_text} | {diff} |")


def _cmd_bench_model(args: argparse.Namespace) -> None:
    import torch

    from ropedreamer_core.models.bench import benchmark_model, machine_limits, markdown_rows, with_floors
    from ropedreamer_core.sim.bench import machine_description

    limits = machine_limits()
    print(
        f"machine: {machine_description()}; {torch.get_num_threads()} threads; matmul peak "
        f"{limits['matmul_gflops_fp32']:.0f} GFLOP/s fp32, {limits['matmul_gflops_bf16']:.0f} bf16; "
        f"matrix-vector {limits['gemv_gbs_1thread']:.0f} GB/s on 1 thread, {limits['gemv_gbs_all']:.0f} on all"
    )
    jobs = [(name, None) for name in args.models] + [(None, path) for path in args.checkpoint]
    results = [with_floors(benchmark_model(name, path, args.repeats), limits) for name, path in jobs]
    print("\n".join(markdown_rows(results)))
    if args.json:
        Path(args.json).write_text(json.dumps({"limits": limits, "models": results}, indent=1) + "\n")


def _cmd_evaluate(args: argparse.Namespace) -> None:
    from ropedreamer_core.evaluation.report import evaluate
    from ropedreamer_core.pretrained import default_checkpoint

    checkpoints = args.checkpoints or [str(default_checkpoint())]
    report = evaluate(
        args.data,
        checkpoints,
        args.out,
        max_rollouts=args.rollouts,
        split=args.split,
        progress=progress_bar("evaluate", "model"),
        physics=args.physics,
        workers=args.workers,
        physics_progress=progress_bar("physics", "rollout"),
        reversed_=args.reversed,
    )
    if report["rollouts"] < args.rollouts:
        print(
            f"note: the {args.split} split holds {report['rollouts']} rollouts, "
            f"fewer than the {args.rollouts} asked for"
        )
    print((Path(args.out) / "report.md").read_text(), end="")
    print(f"report.json, report.md and figures in {args.out}")


def _cmd_benchmark(args: argparse.Namespace) -> None:
    import dataclasses

    from ropedreamer_core.pipelines.benchmark import SCALES, run_benchmark

    overrides = {
        k: v
        for k, v in (("trajectories", args.trajectories), ("epochs", args.epochs), ("minutes", args.minutes))
        if v is not None
    }
    if args.models:
        overrides["models"] = tuple(args.models)
    config = dataclasses.replace(SCALES[args.scale], **overrides)
    summary = run_benchmark(config, args.out, data_dir=args.data, workers=args.workers)
    print((Path(args.out) / "benchmark.md").read_text(), end="")
    print(
        f"benchmark.json, benchmark.md, runs/ and report/ (figures) in {args.out}; {summary['rollouts']} test rollouts"
    )


def _cmd_bag2data(args: argparse.Namespace) -> None:
    from ropedreamer_core.bags.replay import bags_to_dataset

    manifest = bags_to_dataset(args.bags, args.out, actions_per_trajectory=args.actions_per_trajectory, seed=args.seed)
    replay = manifest["replay"]
    for note in replay["notes"]:
        print(f"note: {note}")
    print(
        f"wrote {replay['trajectories']} trajectories x {args.actions_per_trajectory} actions to {args.out} "
        f"from runs of {replay['runs']} paired transitions "
        f"({replay['dropped_transitions']} dropped, {replay['resets']} sim resets)"
    )


def _cmd_score_bag(args: argparse.Namespace) -> None:
    from ropedreamer_core.bags.replay import score_bag

    result = score_bag(args.bag, args.out)
    for note in result["notes"]:
        print(f"note: {note}")
    steps = [s for s in (1, 10, 30, 50) if s <= len(result["rmse_mm_mean"])]
    print(f"{result['scored']} of {result['forecasts']} forecasts scored against the states that followed them")
    print("| step | " + " | ".join(str(s) for s in steps) + " |")
    print("|---|" + "---|" * len(steps))
    print("| RMSE [mm] | " + " | ".join(f"{result['rmse_mm_mean'][s - 1]:.1f}" for s in steps) + " |")
    print(
        "| topology accuracy | " + " | ".join(f"{100 * result['topology_accuracy'][s - 1]:.0f}%" for s in steps) + " |"
    )
    print(f"score.json and figures in {args.out}")


def _cmd_learning_curve(args: argparse.Namespace) -> None:
    from ropedreamer_core.pipelines.learning_curve import curve_table, run_learning_curve

    record = run_learning_curve(
        args.data,
        args.out,
        tuple(args.sizes),
        model=args.model,
        preset=args.preset,
        minutes=args.minutes,
        epochs=args.epochs,
        rollouts=args.rollouts,
        extrapolate_to=args.extrapolate_to,
        reuse=dict(args.reuse),
    )
    print(curve_table(record), end="")
    print(f"curve.json, curve.md and learning_curve.png in {args.out}")


def _cmd_plan_eval(args: argparse.Namespace) -> None:
    import torch

    from ropedreamer_core.models.checkpoint import load_checkpoint
    from ropedreamer_core.planning.cem import CEMPlanner, PlannerConfig
    from ropedreamer_core.planning.evaluation import markdown_table, plan_eval
    from ropedreamer_core.planning.policies import MPC, Greedy, HoldLastState, Oracle, RandomActions
    from ropedreamer_core.pretrained import default_checkpoint

    torch.set_num_threads(args.threads)
    config = PlannerConfig(
        samples=args.samples,
        horizon=args.horizon,
        iterations=args.iterations,
        time_budget_s=args.time_budget,
        seed=args.seed,
    )
    controllers: dict[str, object] = {}
    for path in args.checkpoints or [str(default_checkpoint())]:
        checkpoint = load_checkpoint(path)
        checkpoint.check_rope(70, 0.01)
        controllers[f"MPC, {checkpoint.name}"] = MPC(CEMPlanner(checkpoint.forecaster("fast"), config))
    controllers["MPC, no-change model"] = MPC(CEMPlanner(HoldLastState(), config))
    controllers["greedy (model-free)"] = Greedy()
    controllers["random actions"] = RandomActions(args.seed)
    controllers["oracle (the goal's actions)"] = Oracle()
    report = plan_eval(
        controllers, args.ks, args.episodes, args.out, seed=args.seed, progress=progress_bar("plan-eval", "run")
    )
    print("\n".join(markdown_table(report)))
    print(f"plan_eval.json, plan_eval.md and plan_eval.png in {args.out}")


def _cmd_demo(args: argparse.Namespace) -> None:
    from ropedreamer_core.pipelines.offline_demo import run_demo

    run_demo(Path(args.out), trajectories=args.trajectories, workers=args.workers)


# ------------------------------------------------------------------------------------ parser
def build_parser() -> argparse.ArgumentParser:
    from ropedreamer_core.models.registry import MODEL_NAMES

    parser = _Parser(prog="ropedreamer", description="RopeDreamer: learned rope dynamics (core library CLI).")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("generate", help="simulate a dataset of random pick-and-place trajectories")
    p.add_argument("--trajectories", type=_positive_int, required=True, help="number of trajectories N")
    p.add_argument("--out", required=True, help="output directory (re-run the same command to resume)")
    p.add_argument(
        "--workers", type=_positive_int, default=1, help="worker processes, or CPUs of a local Ray cluster (default 1)"
    )
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool on this machine (default); ray: one Ray task per shard",
    )
    p.add_argument("--address", help="Ray cluster to join (host:port of `ray start --head`; default: start one)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--actions", type=_positive_int, default=100, help="actions per trajectory T (default 100)")
    p.add_argument("--segments", type=_segments, default=70, help="rope segments L (default 70)")
    _add_joints_argument(p)
    p.add_argument("--shard-size", type=_positive_int, default=10, help="trajectories per shard file (default 10)")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser(
        "bench-generate", help="generation throughput: local backend with 1 and N workers, Ray backend, side by side"
    )
    p.add_argument("--out", required=True, help="scratch directory for the three datasets and the table")
    p.add_argument("--trajectories", type=_positive_int, default=16, help="trajectories per run (default 16)")
    p.add_argument("--actions", type=_positive_int, default=50, help="actions per trajectory (default 50)")
    p.add_argument("--segments", type=_segments, default=70, help="rope segments L (default 70)")
    _add_joints_argument(p)
    p.add_argument("--workers", type=_positive_int, default=2, help="workers of the parallel runs (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_bench_generate)

    p = sub.add_parser("dataset-info", help="print a dataset's size and crossing statistics")
    p.add_argument("data", help="dataset directory")
    p.add_argument("--after-step", type=int, default=20, help="count states after this step (default 20)")
    p.add_argument("--json", help="also write the statistics to this JSON file")
    p.set_defaults(func=_cmd_dataset_info)

    p = sub.add_parser("bench-sim", help="simulator speed and deviation from a converged reference")
    p.add_argument("--actions", type=_positive_int, default=20, help="actions to time (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-reference", action="store_true", help="skip the (slow) converged reference")
    p.add_argument(
        "--compare", action="store_true", help="also run the variants of other settings on the same actions (ratios)"
    )
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.set_defaults(func=_cmd_bench_sim)

    p = sub.add_parser("train", help="train a model on a dataset (re-run the same command to resume)")
    p.add_argument("--data", required=True, help="dataset directory (from generate)")
    p.add_argument(
        "--model",
        default="rssm-s",
        choices=MODEL_NAMES,
        metavar="MODEL",
        help=f"one of {', '.join(MODEL_NAMES)} (default rssm-s)",
    )
    p.add_argument("--out", required=True, help="run directory: best.pt, last.pt, metrics.csv")
    p.add_argument(
        "--preset",
        choices=("paper", "fit"),
        default="paper",
        help=(
            "training recipe: paper (default: the paper's settings) or fit (lr 3e-4 with warm-up and cosine decay, "
            "batch 64, mirror augmentation, bf16); the flags below override it"
        ),
    )
    p.add_argument("--epochs", type=_positive_int, help="at most this many epochs (default 200)")
    p.add_argument("--batch-size", type=_positive_int, help="windows per batch (paper 32)")
    p.add_argument("--lr", type=_positive_float, help="Adam learning rate (paper 1e-4)")
    p.add_argument(
        "--lr-schedule", choices=("constant", "cosine"), help="constant (paper) or cosine: warm-up, then decay to lr/10"
    )
    p.add_argument("--warmup-steps", type=int, help="batches of linear warm-up of the cosine schedule")
    p.add_argument("--window", type=_positive_int, help="states per training window (default 24)")
    p.add_argument("--pred-horizon", type=_positive_int, help="open-loop steps of the pred loss (default 8)")
    p.add_argument(
        "--loss-space",
        choices=("state", "positions"),
        help=(
            "errors of rope points after forward kinematics (positions, the models' default) "
            "or of the state vector (state)"
        ),
    )
    p.add_argument(
        "--direction-loss-weight",
        type=float,
        help="weight of the link-direction term beside the positions loss (the model's default otherwise)",
    )
    p.add_argument(
        "--frame",
        choices=("canonical", "local", "world"),
        help=(
            "windows relative to their first state: translated and rotated (canonical, the models' default), "
            "translated (local), or as recorded (world)"
        ),
    )
    p.add_argument(
        "--mirror",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="mirror augmentation y -> -y of half the windows (preset fit: on)",
    )
    p.add_argument(
        "--reverse",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="reversal augmentation: half the windows numbered from the rope's other end (default off)",
    )
    p.add_argument(
        "--train-trajectories",
        type=int,
        help="train on the first N trajectories of the training split (learning curves; default all)",
    )
    p.add_argument(
        "--init",
        help="start from this checkpoint (same model) instead of from scratch: fine-tuning, e.g. on bag2data output",
    )
    p.add_argument(
        "--precision",
        choices=("fp32", "bf16"),
        help="fp32 (paper) or bf16 autocast of the training forward pass (preset fit)",
    )
    p.add_argument(
        "--patience", type=_positive_int, help="early stopping after this many epochs without gain (default 10)"
    )
    p.add_argument("--max-batches", type=int, help="cap batches per epoch (default 0: no cap)")
    p.add_argument("--max-minutes", type=float, help="wall-clock budget of the run in minutes (default 0: none)")
    p.add_argument("--seed", type=int)
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu or cuda")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="one rank of a torchrun launch: data-parallel (DDP; gloo on CPU, NCCL on GPU); "
        "e.g. torchrun --nproc-per-node 2 -m ropedreamer_core train --distributed ...",
    )
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("params", help="parameter counts of the model sizes beside the paper's")
    p.add_argument(
        "--models",
        nargs="+",
        default=[n for n in MODEL_NAMES if "tiny" not in n and "-det-" not in n],
        choices=MODEL_NAMES,
        metavar="MODEL",
    )
    p.add_argument("--segments", type=_segments, default=70, help="rope segments L (default 70)")
    p.set_defaults(func=_cmd_params)

    p = sub.add_parser(
        "bench-model", help="forecast speed, eager vs the fast path, against the machine's matmul and memory limits"
    )
    p.add_argument(
        "--models",
        nargs="*",
        default=["rssm-res-s", "rssm-s", "ganet-s", "inbilstm-s"],
        choices=MODEL_NAMES,
        metavar="MODEL",
        help="freshly initialised models to time (default: the S models)",
    )
    p.add_argument("--checkpoint", action="append", default=[], help="also time this checkpoint through the Forecaster")
    p.add_argument("--repeats", type=_positive_int, default=20, help="timed forecasts per figure (default 20)")
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.set_defaults(func=_cmd_bench_model)

    p = sub.add_parser("evaluate", help="open-loop forecasts (5 warm-up, 50 steps) of checkpoints on a dataset split")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument(
        "--checkpoints", nargs="+", help="checkpoint files (best.pt of each run; default: the shipped checkpoint)"
    )
    p.add_argument("--out", required=True, help="report directory")
    p.add_argument("--rollouts", type=_positive_int, default=500, help="at most this many rollouts (default 500)")
    p.add_argument(
        "--physics",
        action="store_true",
        help="also re-simulate every rollout from its last observed state (a reference row; ~3 s per rollout)",
    )
    p.add_argument("--workers", type=_positive_int, default=1, help="simulation processes for --physics (default 1)")
    p.add_argument("--split", choices=("train", "val", "test"), default="test")
    p.add_argument(
        "--reversed",
        action="store_true",
        help="number every rope from its other end first (do forecasts depend on which end is point 0?)",
    )
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser(
        "benchmark", help="one dataset, RopeDreamer and the baselines trained with the same budget, one report"
    )
    p.add_argument("--out", required=True, help="benchmark directory (re-run the same command to resume)")
    p.add_argument(
        "--scale",
        choices=("cpu", "paper"),
        default="cpu",
        help=(
            "cpu (default: 200 trajectories, 15 min per model, S sizes; under 2 h on 2 cores) "
            "or paper (10000 trajectories, 200 epochs, every size; for a GPU)"
        ),
    )
    p.add_argument("--trajectories", type=_positive_int, help="dataset size N (overrides the scale)")
    p.add_argument("--epochs", type=_positive_int, help="epoch cap per model (overrides the scale)")
    p.add_argument(
        "--minutes", type=float, help="wall-clock budget per model in minutes, 0 for none (overrides the scale)"
    )
    p.add_argument(
        "--models", nargs="+", choices=MODEL_NAMES, metavar="MODEL", help="models to compare (overrides the scale)"
    )
    p.add_argument("--data", help="dataset directory to use or generate (default OUT/data)")
    p.add_argument("--workers", type=_positive_int, default=2, help="simulation worker processes (default 2)")
    p.set_defaults(func=_cmd_benchmark)

    p = sub.add_parser("bag2data", help="turn recorded bags into a dataset (the generator's format)")
    p.add_argument(
        "bags", nargs="+", help="bag directories (or .mcap files) with /rope/state and /rope/executed_action"
    )
    p.add_argument("--out", required=True, help="output dataset directory")
    p.add_argument(
        "--actions-per-trajectory",
        type=_positive_int,
        default=20,
        help="cut runs into trajectories of this many actions (default 20)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the train/val/test split")
    p.set_defaults(func=_cmd_bag2data)

    p = sub.add_parser("score-bag", help="score recorded /rope/forecast messages against the states that followed")
    p.add_argument("bag", help="bag directory (or .mcap file)")
    p.add_argument("--out", required=True, help="directory for score.json and figures")
    p.set_defaults(func=_cmd_score_bag)

    p = sub.add_parser("plan-eval", help="MPC with a checkpoint against model-free controllers, closed loop in the sim")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--checkpoints", nargs="*", help="models to plan with (default: the shipped checkpoint)")
    p.add_argument("--ks", type=_positive_int, nargs="+", default=[5, 10, 20], help="goal distances K [actions]")
    p.add_argument("--episodes", type=_positive_int, default=30, help="episodes per K (default 30)")
    p.add_argument("--samples", type=_positive_int, default=256, help="CEM samples per round (default 256)")
    p.add_argument("--horizon", type=_positive_int, default=10, help="planned actions (default 10)")
    p.add_argument("--iterations", type=_positive_int, default=3, help="CEM rounds at most (default 3)")
    p.add_argument("--time-budget", type=float, default=0.2, help="seconds per replanning step (default 0.2)")
    p.add_argument("--threads", type=_positive_int, default=2, help="torch threads (default 2)")
    p.add_argument("--seed", type=int, default=0, help="episode and sampling seed (default 0)")
    p.set_defaults(func=_cmd_plan_eval)

    p = sub.add_parser(
        "learning-curve", help="one model trained on growing shares of the training split, evaluated and fitted"
    )
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--out", required=True, help="output directory (re-run the same command to resume)")
    p.add_argument(
        "--sizes", type=_positive_int, nargs="+", default=[50, 100, 200, 480], help="training trajectories per point"
    )
    p.add_argument("--model", default="rssm-res-s", choices=MODEL_NAMES, metavar="MODEL")
    p.add_argument("--preset", choices=("paper", "fit"), default="fit", help="training recipe (default fit)")
    p.add_argument("--minutes", type=float, default=0.0, help="wall-clock budget per point [min] (default 0: none)")
    p.add_argument("--epochs", type=_positive_int, default=200, help="epoch cap per point (default 200)")
    p.add_argument("--rollouts", type=_positive_int, default=500, help="at most this many test rollouts (default 500)")
    p.add_argument(
        "--extrapolate-to",
        type=_positive_int,
        default=8000,
        help="extrapolate the fit to this many trajectories (default 8000, the paper's)",
    )
    p.add_argument(
        "--reuse",
        type=_size_and_checkpoint,
        nargs="+",
        default=[],
        metavar="N=CKPT",
        help="a finished run of the same recipe and data standing for size N (e.g. 480=runs/res_s_ds600/best.pt)",
    )
    p.set_defaults(func=_cmd_learning_curve)

    p = sub.add_parser(
        "demo",
        help=(
            "the offline demo: simulate a few trajectories, train a tiny model, "
            "evaluate it (what `make demo-offline` runs)"
        ),
    )
    p.add_argument("--out", default="demo_offline", help="output directory (default demo_offline)")
    p.add_argument(
        "--trajectories", type=_positive_int, default=10, help="trajectories to simulate (default 10, at least 3)"
    )
    p.add_argument("--workers", type=_positive_int, default=2)
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        args.func(args)
    except (CliError, ValueError, OSError, RuntimeError, KeyError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        print(f"ropedreamer {args.command}: error: {message}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"ropedreamer {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
