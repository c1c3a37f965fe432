"""Training recipes as plain data (JSON-able dataclasses).

The `r50` recipes are the paper's (as its released code runs them): AdamW, lr 1e-5,
backbone 1e-6, weight decay 1e-4, batch 1, constant LR, no clipping, no auxiliary loss, conv1 +
layer1 frozen, GD 60 epochs, QD 40 epochs. The paper's rates are for fine-tuning COCO weights;
the `small` general recipe trains from random weights and uses the accelerators measured in
docs/general-detector/accelerators.md (each a field here, so an ablation switches it off).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from models.config import DetrConfig, ModelError, PlainData, get_config

PAPER_SCALES = tuple(range(256, 577, 32))
# Fields by their earlier names: the mixed-in samples were called real photos.
RENAMED_FIELDS = {"real_share": "mixed_share", "real_statuses": "mixed_statuses",
                  "real_empty_share": "mixed_empty_share", "real_open_share": "mixed_open_share"}


@dataclass(frozen=True)
class Recipe(PlainData):
    KIND = "recipe"
    name: str = "paper-gd"
    epochs: int = 60
    batch_size: int = 1
    lr: float = 1e-5
    lr_backbone: float = 1e-6
    weight_decay: float = 1e-4
    # Backbone layers whose output stride is at most this are not trained: 4 is the stem (the
    # paper's code: conv1, bn1 and layer1), 32 the whole backbone, 0 none.
    frozen_stride: int = 4
    schedule: str = "constant"          # "constant" | "cosine" | "step" (x0.1 at lr_drop)
    warmup_steps: int = 0
    lr_drop: float = 2 / 3              # fraction of the run where "step" drops the LR
    min_lr_ratio: float = 0.05          # where "cosine" ends, relative to lr
    clip_max_norm: float = 0.0          # 0 = no gradient clipping
    aux_loss: bool = False
    eos_coef: float = 0.1
    cost_class: float = 1.0
    cost_bbox: float = 5.0
    cost_giou: float = 2.0
    weight_ce: float = 1.0
    weight_bbox: float = 5.0
    weight_giou: float = 2.0
    # Augmentation: with p = 1 - p_augment nothing, else flip (p 0.5) + shorter side in scales.
    p_augment: float = 0.5
    scales: tuple[int, ...] = PAPER_SCALES
    max_size: int = 800
    # Beyond the paper (0 = off): the share of each image's chance of a random crop (DETR's
    # RandomSizeCrop: keeps at least `crop_min` of each side), and of camera effects (exposure,
    # white balance, contrast, saturation, gamma, blur, noise, JPEG; models/data.py).
    p_crop: float = 0.0
    crop_min: float = 0.6
    p_camera: float = 0.0
    # Mixed-in samples given beside the training samples (real photos beside the renders of a
    # general detector; pseudo-labelled captures beside a qualified one's labels): the share of
    # each batch drawn from them, and whether their statuses are used (False: every box trains
    # "a door", status unknown).
    mixed_share: float = 0.0
    mixed_statuses: bool = True
    # The share of the mixed-in samples that show no door (hard negatives); -1: as the set has them.
    mixed_empty_share: float = -1.0
    # Of those with a door (when mixed_empty_share >= 0), the share drawn from those showing an
    # open door; -1: as the set has them.
    mixed_open_share: float = -1.0
    # Fine-tuning with pseudo-labelled captures (models/pseudo_labels.py) beside the labelled ones:
    # the share of each batch drawn from them (0 = none), the score their boxes need, and how
    # many times the model they trained becomes the teacher of the next (models.self_training);
    # pseudo_statuses False: every pseudo box trains "a door", its status learnt from labels only;
    # pseudo_student: the weights each student starts from (models.pseudo_labels.PSEUDO_STUDENTS).
    pseudo_share: float = 0.0
    pseudo_min_score: float = 0.7
    pseudo_statuses: bool = True
    pseudo_student: str = "general"
    pseudo_rounds: int = 1              # each round's model pseudo-labels anew for the next

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Recipe":
        data = dict(data)
        for old, new in RENAMED_FIELDS.items():  # a recipe written before the rename reads the same
            if old in data:
                data.setdefault(new, data.pop(old))
        # The detections were once taken by a choice of rules; "confident" (as they are) is what remains.
        if data.get("pseudo_rule", "confident") != "confident":
            raise ModelError(f"pseudo_rule {data['pseudo_rule']!r} is no longer offered: pseudo-labels are the "
                             "model's confident detections as they are; drop the field")
        data.pop("pseudo_rule", None)
        if "freeze_stem" in data:  # the stem alone (stride 4) or nothing, as frozen_stride says it
            data.setdefault("frozen_stride", 4 if data.pop("freeze_stem") else 0)
        return cls.from_fields(data, f"known: {sorted(cls.__dataclass_fields__)}")


# From random weights on 2 CPU cores (docs/general-detector/accelerators.md): rates 20x the
# paper's, the whole backbone trained, warm-up + cosine decay, clipping, auxiliary decoding
# losses, batches of 8 at the robot camera's 320x240 with mild rescaling. Few epochs over many
# buildings, because buildings, not epochs, are what the detector lacks. Renders only: real
# photos in the batches from random weights cost the renders more than they gave the photos
# (the model card), so they come in a second stage.
SMALL_GENERAL = Recipe(
    name="small-gd-scratch", epochs=8, batch_size=8, lr=2e-4, lr_backbone=2e-4, weight_decay=1e-4,
    frozen_stride=0, schedule="cosine", warmup_steps=200, clip_max_norm=0.1, aux_loss=True,
    scales=(208, 224, 240, 256, 272), max_size=368,
)

# The second stage for real cameras (`train-general --init GD --real DIR --recipe
# small-gd-real-finetune`): three passes over 8 simulated buildings with real photos taking
# half of every batch (three in four of them with a door), random crops and camera effects to
# vary what the renderer makes too clean (what each part measured: the model card).
SMALL_GENERAL_REAL_FINETUNE = SMALL_GENERAL.with_(
    name="small-gd-real-finetune", epochs=3, warmup_steps=100,
    p_crop=0.3, p_camera=0.5, mixed_share=0.5, mixed_empty_share=0.25,
)

# Fine-tuning the small GD on one building's labelled quarter(s): the paper's shape (40 epochs,
# from the GD weights, a fresh optimizer, stem frozen) at rates for a model trained at 2e-4.
# Where the rest of the building is given too (the active order's rows), its pseudo-labels take
# half of every batch, their boxes doors of no status (a teacher of few labels calls many open
# doors closed), and the student starts from its teacher's weights; each of the three was
# measured against its alternative on two never-seen buildings (bench/README.md).
SMALL_QUALIFIED = Recipe(
    name="small-qd", epochs=40, batch_size=4, lr=5e-5, lr_backbone=5e-6, weight_decay=1e-4,
    frozen_stride=4, schedule="constant", clip_max_norm=0.1, aux_loss=True,
    scales=(208, 224, 240, 256, 272), max_size=368, pseudo_share=0.5, pseudo_statuses=False,
    pseudo_student="teacher",
)


# The pretrained `lite0` general detector, in one stage: ImageNet features need no stage of
# renders alone, so real photos take half of every batch from the start, with the crops and
# camera effects of the small second stage. DETR's rates: the backbone at a tenth of the rest;
# the layers at stride 4 and finer stay as ImageNet trained them (their backward pass is most
# of a step's time on a CPU).
LITE0_GENERAL = SMALL_GENERAL_REAL_FINETUNE.with_(
    name="lite0-gd", epochs=2, lr=2e-4, lr_backbone=2e-5, frozen_stride=8, warmup_steps=200,
)

# Fine-tuning `lite0` on one building: `small-qd`'s shape with the backbone frozen up to stride 8.
LITE0_QUALIFIED = SMALL_QUALIFIED.with_(name="lite0-qd", frozen_stride=8)

# `mnv2-oid` (the Open Images MobileNetV2) is trained as `lite0` is: the same stages and rates.
MNV2_OID_GENERAL = LITE0_GENERAL.with_(name="mnv2-oid-gd")
MNV2_OID_QUALIFIED = LITE0_QUALIFIED.with_(name="mnv2-oid-qd")
# Its quick fine-tune (`--recipe mnv2-oid-qd-frozen`, or the worker's qualified_recipe
# {"frozen_stride": 32}): the whole backbone frozen, so it trains on each view's stored features
# (models/feature_cache.py): a quarter of the default's time on a fresh building, for 1.2 and
# 2.7 points of standard AP on two (the mnv2-oid card, "Qualification"): not the default.
MNV2_OID_QUALIFIED_FROZEN = MNV2_OID_QUALIFIED.with_(name="mnv2-oid-qd-frozen", frozen_stride=32)

# The five stages that made the shipped general detector (models/weights/README.md), each a
# `train-general --recipe NAME`: renders alone first (the transformer from `small`, the backbone
# from the package), as `small` had many epochs of renders before its real passes; then two
# passes with real photos in half of every batch, the backbone at the rate of the rest; then
# one with real photos in a quarter, which raised the open doors of renders and photos alike;
# then one with half of the real door photos showing an open door (they are one in six of the
# real doors); then the same at a quarter of the rates, a polish. (A sixth stage, the polish again
# with half of the real validation photos among the real ones, shipped for a day: on photos held
# out from it, as the robot sees them, it did no better; the mnv2-oid card, "Cross-fold".)
MNV2_OID_RENDERS = MNV2_OID_GENERAL.with_(name="mnv2-oid-gd-renders", epochs=5, mixed_share=0.0)
MNV2_OID_REAL = MNV2_OID_GENERAL.with_(name="mnv2-oid-gd-real", epochs=2, lr_backbone=2e-4)
MNV2_OID_REAL_QUARTER = MNV2_OID_REAL.with_(name="mnv2-oid-gd-real-quarter", epochs=1, mixed_share=0.25)
MNV2_OID_REAL_OPEN = MNV2_OID_REAL_QUARTER.with_(name="mnv2-oid-gd-real-open", mixed_open_share=0.5)
MNV2_OID_REAL_OPEN_POLISH = MNV2_OID_REAL_OPEN.with_(name="mnv2-oid-gd-real-open-polish", lr=5e-5,
                                                     lr_backbone=5e-5)
# The stages in the order they run.
MNV2_OID_STAGES = (MNV2_OID_RENDERS, MNV2_OID_REAL, MNV2_OID_REAL_QUARTER, MNV2_OID_REAL_OPEN,
                   MNV2_OID_REAL_OPEN_POLISH)

PAPER_GENERAL = Recipe()
PAPER_QUALIFIED = Recipe(name="paper-qd", epochs=40)

# Each model configuration names its recipes: (general, qualified). A new configuration adds
# its line here; nothing falls back to another configuration's recipe.
RECIPES: dict[str, tuple[Recipe, Recipe]] = {
    "r50": (PAPER_GENERAL, PAPER_QUALIFIED),
    "small": (SMALL_GENERAL, SMALL_QUALIFIED),
    "lite0": (LITE0_GENERAL, LITE0_QUALIFIED),
    "mnv2-oid": (MNV2_OID_GENERAL, MNV2_OID_QUALIFIED),
}


# Every recipe by its name, for `--recipe NAME`: each configuration's pair, and the stages
# that no configuration uses by default.
NAMED: dict[str, Recipe] = {r.name: r for r in (*(r for pair in RECIPES.values() for r in pair),
                                                SMALL_GENERAL_REAL_FINETUNE, *MNV2_OID_STAGES,
                                                MNV2_OID_QUALIFIED_FROZEN)}


def named_recipe(name: str) -> Recipe:
    """The recipe called `name` (models.recipes.NAMED)."""
    if name not in NAMED:
        raise ModelError(f"no recipe is called {name!r}; known: {', '.join(sorted(NAMED))}, or a JSON "
                         "object of fields to change")
    return NAMED[name]


def _recipes(config: "str | DetrConfig") -> tuple[Recipe, Recipe]:
    name = get_config(config).name
    if name not in RECIPES:
        raise ModelError(f"model config {name!r} has no recipes; add its (general, qualified) pair to "
                         f"models.recipes.RECIPES (known: {sorted(RECIPES)})")
    return RECIPES[name]


def general_recipe(config: "str | DetrConfig" = "small") -> Recipe:
    """The recipe that trains a general detector for `config`."""
    return _recipes(config)[0]


def qualified_recipe(config: "str | DetrConfig" = "small") -> Recipe:
    """The recipe that fine-tunes a general detector on one environment."""
    return _recipes(config)[1]
