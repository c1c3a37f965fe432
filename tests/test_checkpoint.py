"""Checkpoint files: ours round-trip exactly; the official file loads with and without its heads."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from models import Detector, ModelError
from models.checkpoint import load_file

torch.set_num_threads(1)
KEYS = Path(__file__).parent / "data" / "detr-r50-checkpoint-keys.txt"


def test_save_load_round_trip_is_exact(tmp_path):
    detector = Detector.build("small", seed=3)
    path = detector.save(tmp_path / "gd.pt", {"kind": "general"})
    loaded = Detector.load(path)
    assert loaded.config == detector.config
    assert loaded.meta["kind"] == "general"
    for (name, a), (_, b) in zip(detector.model.state_dict().items(), loaded.model.state_dict().items()):
        assert torch.equal(a, b), name
    x = torch.randn(1, 3, 240, 320)
    with torch.no_grad():
        assert torch.equal(detector.model(x)["pred_boxes"], loaded.model(x)["pred_boxes"])
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write left no temporary file


def test_seeded_builds_are_equal_and_seeds_differ():
    a, b, c = (Detector.build("small", seed=s) for s in (1, 1, 2))
    wa, wb, wc = (d.model.input_proj.weight for d in (a, b, c))
    assert torch.equal(wa, wb) and not torch.equal(wa, wc)


def test_bad_files_are_one_line_model_errors(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        Detector.load(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match="not a readable torch checkpoint"):
        Detector.load(junk)
    official_like = tmp_path / "official.pth"
    torch.save({"model": {"x": torch.zeros(1)}}, official_like)
    with pytest.raises(ModelError, match="from_official"):
        Detector.load(official_like)
    with pytest.raises(ModelError, match="not the official DETR-R50"):
        Detector.from_official(official_like)


@pytest.fixture(scope="module")
def official_file(tmp_path_factory) -> tuple[Path, dict[str, torch.Tensor]]:
    """A file with exactly the official checkpoint's 458 names and shapes, random values
    (FrozenBatchNorm statistics kept sane so the network's outputs are finite)."""
    generator = torch.Generator().manual_seed(0)
    state = {}
    for line in KEYS.read_text().splitlines():
        name, shape = line.split()
        size = tuple(int(n) for n in shape.split("x"))
        if name.endswith("running_var"):
            state[name] = torch.rand(size, generator=generator) + 0.5
        elif name.endswith("running_mean") or name.endswith(".bias"):
            state[name] = torch.randn(size, generator=generator) * 0.01
        else:
            state[name] = torch.randn(size, generator=generator) * 0.02
    path = tmp_path_factory.mktemp("official") / "detr-r50-e632da11.pth"
    torch.save({"model": state}, path)
    return path, state


def test_official_with_heads_uses_every_tensor(official_file):
    path, state = official_file
    detector = Detector.from_official(path, keep_heads=True)
    loaded = detector.model.state_dict()
    assert set(loaded) == set(state) and len(loaded) == 458
    assert all(torch.equal(loaded[k], v) for k, v in state.items())
    with torch.no_grad():
        out = detector.model(torch.randn(1, 3, 240, 320))
    assert out["pred_logits"].shape == (1, 100, 92)
    assert torch.isfinite(out["pred_boxes"]).all()


def test_official_paper_heads_reinitialised(official_file, tmp_path):
    path, state = official_file
    detector = Detector.from_official(path)
    loaded = detector.model.state_dict()
    assert loaded["class_embed.weight"].shape == (3, 256)
    assert loaded["query_embed.weight"].shape == (10, 256)
    kept = [k for k in state if k not in ("class_embed.weight", "class_embed.bias", "query_embed.weight")]
    assert len(kept) == 455 and all(torch.equal(loaded[k], state[k]) for k in kept)
    assert detector.config.name == "r50"
    # and it saves and loads as one of ours
    again = Detector.load(detector.save(tmp_path / "r50.pt"))
    assert torch.equal(again.model.class_embed.weight, detector.model.class_embed.weight)


def test_official_with_a_wrong_shape_is_refused(official_file, tmp_path):
    path, state = official_file
    broken = dict(state)
    broken["input_proj.weight"] = torch.zeros(128, 2048, 1, 1)
    bad = tmp_path / "bad.pth"
    torch.save({"model": broken}, bad)
    with pytest.raises(ModelError, match="input_proj.weight"):
        Detector.from_official(bad)


def test_training_checkpoint_is_also_loadable(tmp_path):
    from models.checkpoint import checkpoint_payload, save_file

    detector = Detector.build("small", seed=0)
    save_file(tmp_path / "last.pt", checkpoint_payload(detector.model.state_dict(), detector.config.to_dict(),
                                                        {}, {"epoch": 1}))
    assert load_file(tmp_path / "last.pt")["train"]["epoch"] == 1
    assert Detector.load(tmp_path / "last.pt").config.name == "small"
