"""``ropedreamer benchmark``: every model trained with the same budget on one dataset, one report."""

from __future__ import annotations

import json

import pytest

from ropedreamer_core.cli import main
from ropedreamer_core.pipelines.benchmark import SCALES

pytestmark = pytest.mark.slow  # simulation, training or several processes per test (make test-fast leaves them out)


def test_benchmark_trains_and_reports_every_model(long_dataset_dir, tmp_path, capsys):
    out = tmp_path / "bench"
    args = [
        "benchmark",
        "--out",
        str(out),
        "--data",
        str(long_dataset_dir),
        "--epochs",
        "2",
        "--models",
        "rssm-tiny",
        "ganet-tiny",
        "inbilstm-tiny",
    ]
    assert main(args) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "benchmark.json").read_text())
    assert summary["trajectories"] == 3  # the dataset already there is used as it is
    assert set(summary["budget"]) == {"rssm-tiny", "ganet-tiny", "inbilstm-tiny"}
    for budget in summary["budget"].values():
        assert budget["epochs"] == 2 and budget["finished"] == "reached 2 epochs" and 1 <= budget["best_epoch"] <= 2
    report = json.loads((out / "report" / "report.json").read_text())
    assert set(report["models"]) == {"rssm-tiny", "ganet-tiny", "inbilstm-tiny"}
    assert {m["family"] for m in report["models"].values()} == {"rssm", "ganet", "inbilstm"}
    assert all(len(m["rmse_mm_mean"]) == 50 and m["step_latency_ms_batch1"] > 0 for m in report["models"].values())
    figures = {p.name for p in (out / "report").iterdir()}
    assert {
        "rmse_vs_ganet.png",
        "rmse_vs_inbilstm.png",
        "latency.png",
        "overlay_t20.png",
        "topology_per_step.png",
    } <= figures
    assert "| ganet-tiny | 2 |" in printed and "| inbilstm-tiny |" in printed and "no change" in printed
    # re-running resumes: nothing is trained again
    assert main(args) == 0
    assert json.loads((out / "benchmark.json").read_text())["budget"] == summary["budget"]


def test_scales_name_the_papers_settings():
    cpu, paper = SCALES["cpu"], SCALES["paper"]
    assert cpu.models == ("rssm-s", "rssm-det-s", "ganet-s", "inbilstm-s") and cpu.minutes > 0
    assert paper.trajectories == 10_000 and paper.epochs == 200 and paper.minutes == 0
    assert {"rssm-l", "ganet-xl", "ganet-quat-xs", "inbilstm-l"} <= set(paper.models)
