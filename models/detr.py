"""The DETR detector module (facebookresearch/detr, models/detr.py), `build(config)`.

Output format, as in the original: {"pred_logits": [B, Q, num_classes + 1],
"pred_boxes": [B, Q, 4] (cx, cy, w, h in 0..1)}, plus "aux_outputs" (one such dict per earlier
decoder layer) while training. During training with `num_groups` > 1 the Q is
`num_queries * num_groups`; in eval mode only group 0 runs, so inference is a plain DETR.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from models.backbone import Backbone
from models.box_ops import box_cxcywh_to_xyxy
from models.config import DetrConfig
from models.dense import DenseHead
from models.position_encoding import PositionEmbeddingSine
from models.transformer import MLP, Transformer


class Joiner(nn.Sequential):
    """`backbone.0` is the ResNet, `backbone.1` the position encoding (the official layout)."""

    def forward(self, x: Tensor, mask: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        features, mask = self[0](x, mask)
        return features, mask, self[1](mask).to(features.dtype)


class DETR(nn.Module):
    def __init__(self, config: DetrConfig):
        super().__init__()
        d = config.hidden_dim
        self.config = config
        self.num_queries = config.num_queries
        self.num_groups = config.num_groups
        self.backbone = Joiner(Backbone(config), PositionEmbeddingSine(d // 2, offset=config.position_offset))
        self.transformer = Transformer(d, config.nheads, config.enc_layers, config.dec_layers,
                                       config.dim_feedforward, config.dropout, config.anchor_queries)
        self.class_embed = nn.Linear(d, config.num_classes + 1)
        self.bbox_embed = MLP(d, d, 4, 3)
        total_queries = config.num_queries * config.num_groups
        self.query_embed = nn.Embedding(total_queries, 4 if config.anchor_queries else d)
        self.input_proj = nn.Conv2d(config.num_channels, d, kernel_size=1)
        # Training-only dense auxiliary head on the encoder (models/dense.py); unused at inference.
        self.dense_head = DenseHead(d, config.num_classes) if config.dense_aux else None
        if config.anchor_queries:
            self.transformer.decoder.box_refine = self.bbox_embed  # shared: refinement = prediction
            reset_anchors(self.query_embed)
            # Refinement starts as the identity, so the first predictions are the anchors
            # themselves (DAB / Deformable DETR do the same).
            nn.init.zeros_(self.bbox_embed.layers[-1].weight)
            nn.init.zeros_(self.bbox_embed.layers[-1].bias)

    def forward(self, x: Tensor, mask: Tensor | None = None) -> dict:
        """x: [B, 3, H, W] normalised; mask: [B, H, W] True on padding (None = no padding)."""
        if mask is None:
            mask = torch.zeros(x.shape[0], x.shape[2], x.shape[3], dtype=torch.bool, device=x.device)
        return self.decode(*self.backbone(x, mask))

    def decode(self, features: Tensor, mask: Tensor, pos: Tensor | None = None) -> dict:
        """What follows the backbone: its features [B, C, h, w], their mask [B, h, w] (True on
        padding) and position encoding (None: from the mask) -> the outputs of `forward`.
        Training on a fixed backbone's stored features (models/feature_cache.py) starts here."""
        if pos is None:
            pos = self.backbone[1](mask).to(features.dtype)
        groups = self.num_groups if self.training else 1
        queries = self.query_embed.weight[: self.num_queries * groups]
        src = self.input_proj(features)
        hs, anchor_boxes, memory = self.transformer(src, mask, queries, pos,
                                                    group_mask(self.num_queries, groups, features.device))
        logits = self.class_embed(hs)
        boxes = anchor_boxes if anchor_boxes is not None else self.bbox_embed(hs).sigmoid()
        out = {"pred_logits": logits[-1], "pred_boxes": boxes[-1]}
        if self.training:
            out["aux_outputs"] = [{"pred_logits": a, "pred_boxes": b} for a, b in zip(logits[:-1], boxes[:-1])]
            if self.dense_head is not None:
                dense_logits, dense_ltrb = self.dense_head(memory)
                out["dense_outputs"] = {"logits": dense_logits, "ltrb": dense_ltrb, "shape": tuple(src.shape[-2:]),
                                        "mask": mask}
        return out


def group_mask(num_queries: int, groups: int, device: torch.device) -> Tensor | None:
    """[G*Q, G*Q] bool, True where a query may not attend (another group's queries)."""
    if groups == 1:
        return None
    group = torch.arange(groups * num_queries, device=device) // num_queries
    return group[:, None] != group[None, :]


def reset_anchors(embedding: nn.Embedding) -> None:
    """Anchors start spread over the image (x, y uniform) with a door-ish size, as logits."""
    with torch.no_grad():
        n = embedding.weight.shape[0]
        xy = torch.rand(n, 2) * 0.9 + 0.05
        wh = torch.tensor([0.15, 0.4]).expand(n, 2)
        embedding.weight.copy_(torch.logit(torch.cat([xy, wh], dim=1)))


def reset_heads(model: DETR) -> None:
    """Fresh query embedding and class head (the paper's recipe on top of COCO weights)."""
    if model.config.anchor_queries:
        reset_anchors(model.query_embed)
    else:
        model.query_embed.reset_parameters()
    model.class_embed.reset_parameters()


def build(config: DetrConfig) -> DETR:
    return DETR(config)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@torch.no_grad()
def postprocess(outputs: dict, sizes: Tensor) -> list[dict[str, Tensor]]:
    """Per image, one detection per query: the best non-background class and its box.

    sizes: [B, 2] (height, width) of the original images -> per image "scores" [Q],
    "labels" [Q], "boxes" [Q, 4] (x1, y1, x2, y2 in pixels). No NMS, as in DETR.
    """
    prob = outputs["pred_logits"].softmax(-1)
    scores, labels = prob[..., :-1].max(-1)
    boxes = box_cxcywh_to_xyxy(outputs["pred_boxes"])
    h, w = sizes.unbind(1)
    boxes = boxes * torch.stack([w, h, w, h], dim=1)[:, None, :].to(boxes.dtype)
    return [{"scores": s, "labels": l, "boxes": b} for s, l, b in zip(scores, labels, boxes)]
