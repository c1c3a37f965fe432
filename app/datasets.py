"""Labelled images as `models.Sample` lists: COCO folders on disk and an environment's captures.

    folders = coco_folders(["datasets/sim-v2"])            # each COCO folder, sorted
    samples = coco_samples(["datasets/sim-v2"])            # all their images
    quarters = coco_quarters(folder, seed=0)               # {1: [...], ..., 4: [...]}
    samples = environment_samples(store, env.id, (1, 2))   # labelled captures of quarters 1 and 2
    quarters, hours = environment_quarters(store, "floor-2")
    tags = lighting_tags(samples, environment_lighting(store, env.id))  # None unless day and night

Each image's lighting (day, night or unknown) is kept beside the samples, keyed by image file:
models takes plain samples and is told the split as one tag per sample.

A COCO folder is split into the quarters `doorqual import` would give its images in an
environment of the same seed, so `qualify --dataset` and `qualify --env` run the same protocol.
`models` is imported only when a function runs: the command line builds its parser without torch.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

from app.errors import UsageError
from storage.quarters import QUARTERS
from storage.records import LIGHTING

# The lightings whose presence side by side makes a day/night split worth showing.
SPLIT_LIGHTINGS = ("day", "night")

if TYPE_CHECKING:
    from models import Sample
    from storage import Store


def coco_folders(paths: list[str]) -> list[Path]:
    """The COCO folders named by `paths`, each a COCO folder (it holds annotations.json) or a
    folder of them (their annotations.json one level down, taken in sorted order)."""
    folders: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if (path / "annotations.json").is_file():
            folders.append(path)
            continue
        inner = sorted(p.parent for p in path.glob("*/annotations.json")) if path.is_dir() else []
        if not inner:
            raise UsageError(f"{path} holds no annotations.json (nor do its subfolders); "
                             "give a COCO folder such as doorqual simulate writes")
        folders.extend(inner)
    return folders


def coco_samples(paths: list[str]) -> list[Sample]:
    """Every image of the COCO folders named by `paths` (see coco_folders), folder by folder."""
    from models.data import load_coco_folder

    return [s for folder in coco_folders(paths) for s in load_coco_folder(folder)]


def coco_quarters(folder: Path, seed: int) -> dict[int, list[Sample]]:
    """A COCO folder's images in quarters 1..4 by the environments' seeded split (the quarters
    `doorqual import` would give them in an environment with this seed)."""
    from labeling.quarters import split
    from models.data import load_coco_folder

    samples = load_coco_folder(folder)
    missing = [s.image for s in samples if not Path(s.image).is_file()]
    if missing:
        raise UsageError(f"{folder}: image {missing[0]} is missing ({len(missing)} in all); "
                         "fix annotations.json or copy the images next to it")
    if len(samples) < len(QUARTERS):
        raise UsageError(f"{folder} has {len(samples)} images; the protocol needs at least 4 (one per quarter)")
    shas = [hashlib.sha256(Path(s.image).read_bytes()).hexdigest() for s in samples]
    quarters: dict[int, list[Sample]] = {q: [] for q in QUARTERS}
    for sample, quarter in zip(samples, split(seed, shas)):
        quarters[quarter].append(sample)
    return quarters


def environment_samples(store: Store, env_id: int, quarters: tuple[int, ...]) -> list[Sample]:
    """The labelled captures of these quarters, quarter by quarter, as samples (image file, boxes,
    labels, image_id = capture id); skipped captures are left out, labelled ones without doors
    are negatives."""
    from models import Sample

    out = []
    for quarter in quarters:
        for capture in store.captures(env_id, quarter=quarter, labelled=True):
            boxes = store.boxes(capture.id)
            out.append(Sample(str(store.image_path(capture.id)),
                              [[b.x1, b.y1, b.x2, b.y2] for b in boxes], [int(b.status) for b in boxes],
                              image_id=capture.id))
    return out


def environment_quarters(store: Store, name: str) -> tuple[dict[int, list[Sample]], dict[int, float]]:
    """The environment's labelled captures by quarter ({1: samples, ..., 4: samples}), and the
    hours spent labelling each quarter ({1: hours, ...})."""
    env = store.environment(name)
    quarters = {q: environment_samples(store, env.id, (q,)) for q in QUARTERS}
    hours = {q: store.label_hours(env.id, (q,)) for q in QUARTERS}
    return quarters, hours


# --- lighting -------------------------------------------------------------------------------------

def coco_lighting(paths: list[str]) -> dict[str, str]:
    """{image file: lighting} for every image of the COCO folders named by `paths` (see
    coco_folders), the file as models.data.load_coco_folder names it; an image whose entry in
    annotations.json has no lighting, or another word, is "unknown"."""
    from models.data import coco_image_path

    lighting: dict[str, str] = {}
    for folder in coco_folders(paths):
        try:
            images = json.loads((folder / "annotations.json").read_text()).get("images", [])
        except (OSError, ValueError, AttributeError):
            continue  # load_coco_folder gives the reason when the samples are read
        for image in images if isinstance(images, list) else []:
            if not isinstance(image, dict) or "file_name" not in image:
                continue
            file = coco_image_path(folder, image["file_name"])
            lighting[str(file)] = image.get("lighting") if image.get("lighting") in LIGHTING else "unknown"
    return lighting


def environment_lighting(store: Store, env_id: int) -> dict[str, str]:
    """{image file: lighting} for every capture of the environment, the file as
    environment_samples names it."""
    return {str(store.images.path(c.sha256, c.ext)): c.lighting for c in store.captures(env_id)}


def lighting_tags(samples: Sequence[Sample], lighting: Mapping[str, str]) -> list[str] | None:
    """Each sample's lighting ("unknown" when `lighting` does not know its file), or None when
    the samples are not both day and night: a split needs the two to compare."""
    tags = [lighting.get(str(sample.image), "unknown") for sample in samples]
    return tags if set(SPLIT_LIGHTINGS) <= set(tags) else None
