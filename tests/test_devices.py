"""--device: auto picks CUDA when there is one; the CPU path is what it was; CUDA runs (marked
`cuda`, skipped without a GPU) train, predict and load back on the CPU."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from app.cli import main
from models import Detector, ModelError
from models.device import autocast, loader_workers, resolve_device
from tests.test_train import SAMPLES, TINY, tiny_detector, weights

cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")


def test_auto_is_a_cuda_gpu_when_there_is_one_else_the_cpu():
    expected = "cuda" if torch.cuda.is_available() else ("mps" if torch.backends.mps.is_available() else "cpu")
    assert resolve_device("auto").type == expected
    assert resolve_device(None).type == expected and resolve_device("CPU") == torch.device("cpu")


@pytest.mark.parametrize("name,says", [("cuda:99", "no such CUDA GPU"), ("cuda:x", "cuda:N with N a GPU number"),
                                       ("tpu", "is not one of auto, cpu, cuda, cuda:N, mps")])
def test_devices_that_are_not_here_are_refused_with_a_reason(name, says):
    with pytest.raises(ModelError, match=says):
        resolve_device(name)


def test_cli_device_not_here_is_one_line_and_exit_2(tmp_path, capsys):
    from PIL import Image

    Image.fromarray(np.zeros((48, 64, 3), np.uint8)).save(tmp_path / "a.png")
    assert main(["predict", str(tmp_path / "a.png"), "--device", "cuda:99"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no such CUDA GPU" in err


def test_the_cpu_path_has_no_mixed_precision_and_no_loader_processes(tmp_path):
    cpu = torch.device("cpu")
    assert loader_workers(cpu) == 0
    with autocast(cpu):
        assert not torch.is_autocast_enabled()
    a = tiny_detector().to("cpu")
    from models.train import train

    trained = train(a, SAMPLES, TINY, workdir=tmp_path / "a", device="cpu", seed=5)
    again = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "b", seed=5)
    assert all(torch.equal(x, y) for x, y in zip(weights(trained), weights(again)))


@pytest.mark.cuda
@cuda
def test_cuda_training_predicts_and_its_checkpoint_loads_on_the_cpu(tmp_path):
    from models.train import train

    detector = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "gpu", device="cuda")
    assert detector.device.type == "cuda"
    found = detector.predict(SAMPLES[0].rgb())
    assert len(found) == detector.config.num_queries
    loaded = Detector.load(detector.save(tmp_path / "gpu.pt"))
    assert loaded.device.type == "cpu"
    on_cpu = loaded.predict(SAMPLES[0].rgb())
    # bfloat16 on the GPU against float32 on the CPU: the same detections up to rounding.
    assert [d.status for d in found[:3]] == [d.status for d in on_cpu[:3]]
    assert max(abs(a.score - b.score) for a, b in zip(found, on_cpu)) < 0.05
