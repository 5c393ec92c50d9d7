"""`litchi bench budget`: each stage's work against a floor; the graphs' work from onnxruntime's profile."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from litchi_torch.cli import main
from litchi_torch.errors import InputError
from litchi_torch.evaluation.budget import bench_budget, graph_work, machine_peaks
from litchi_torch.runtime.bundle import DEFAULT_BUNDLE
from litchi_torch.training.export import export_onnx


class _Net(nn.Module):
    """A plain, a depthwise and a strided convolution, then a matrix product: work known by hand."""

    def __init__(self) -> None:
        super().__init__()
        self.plain = nn.Conv2d(3, 8, 3, padding=1)
        self.depthwise = nn.Conv2d(8, 8, 3, padding=1, groups=8)
        self.strided = nn.Conv2d(8, 16, 1, stride=2)
        self.weight = nn.Parameter(torch.randn(16, 5))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.strided(self.depthwise(torch.relu(self.plain(x))))
        return y.permute(0, 2, 3, 1) @ self.weight


def test_graph_work_counts_the_multiply_adds_of_each_node(tmp_path) -> None:
    h, w = 32, 48
    model = export_onnx(
        _Net().eval(), torch.rand(1, 3, h, w), tmp_path / "net.onnx", output_names=["y"], dynamic_hw=False
    )
    work = graph_work(model, {"rgb": np.random.rand(1, 3, h, w).astype(np.float32)}, repeat=2)
    by_hand = h * w * 8 * 3 * 9 + h * w * 8 * 9 + (h // 2) * (w // 2) * 16 * 8 + (h // 2) * (w // 2) * 5 * 16
    assert work["macs"] == by_hand
    # Every node writes at least its output: four float32 tensors of these shapes.
    assert work["bytes"] >= 4 * (h * w * 8 * 2 + (h // 2) * (w // 2) * (16 + 5))
    assert work["ms"] > 0 and "Conv" in work["ops"] and len(work["ops"]) <= 5


def test_gemm_and_typed_outputs_are_counted(tmp_path) -> None:
    # A linear layer on a 2-D input exports as Gemm; arg-max writes int64 (8 bytes an element).
    net = nn.Sequential(nn.Flatten(), nn.Linear(3 * 8 * 8, 7)).eval()

    class _Argmax(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return net(x).argmax(1)

    model = export_onnx(_Argmax(), torch.rand(1, 3, 8, 8), tmp_path / "gemm.onnx", output_names=["y"], dynamic_hw=False)
    work = graph_work(model, {"rgb": np.random.rand(1, 3, 8, 8).astype(np.float32)}, repeat=1)
    assert work["macs"] == 3 * 8 * 8 * 7
    assert work["bytes"] >= 7 * 4 + 8


def test_machine_peaks_are_rates_a_core_can_have() -> None:
    peaks = machine_peaks()
    assert 1e8 < peaks["mac_per_s"] < 1e12 and 1e8 < peaks["bytes_per_s"] < 1e12


def test_budget_gives_every_stage_its_work_time_and_floor() -> None:
    result = bench_budget((640, 480), 1, DEFAULT_BUNDLE)
    stages = [r["stage"] for r in result["rows"]]
    assert stages[0].startswith("rectify") and stages[-1] == "NCC matching" and "detector graph" in stages
    assert all(r["ms"] > 0 and r["floor_ms"] > 0 for r in result["rows"])
    assert set(result["operators"]) == {s for s in stages if "graph" in s}
    # The detector's work at 640x480 is Lite0 to stride 32 and the head: over 2 G multiply-adds,
    # against tens of millions for the paper's graph.
    work = {r["stage"]: r["work"] for r in result["rows"]}
    assert (
        work["detector graph"].startswith("640x480: 2,")
        and " M multiply-adds" in work["graph (features, classifiers, fusion)"]
    )


def test_budget_refuses_what_it_cannot_measure() -> None:
    with pytest.raises(InputError, match="needs a bundle"):
        bench_budget((640, 480), 1, None)
    with pytest.raises(InputError, match="640x480 or 1280x960"):
        bench_budget((800, 600), 1, DEFAULT_BUNDLE)


def test_budget_takes_one_thread_count_and_the_bundle_as_it_is(capsys) -> None:
    for argv, words in (
        (["--threads", "1", "2"], "run it with --threads 1"),
        (["--threads", "2"], "run it with --threads 1"),
        (["--threads", "1", "--set", "stereo.matching.blur_sigma_px=2"], "runs the bundle as it is"),
    ):
        assert main(["bench", "budget", "--model", str(DEFAULT_BUNDLE), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err
