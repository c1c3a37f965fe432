"""A dense auxiliary loss on the encoder's output (training only).

From random weights, DETR's Hungarian loss reaches the backbone through a handful of matched
queries per image, and the encoder takes long to learn where doors are (DETR's well-known plateau,
where every query predicts an average box).
This head asks every encoder token, one to many, for the class of the door whose box contains its
cell (closed, open, or background) and the distances from its cell centre to that box's sides —
an FCOS-style signal that reaches every cell of every image. It is dropped at inference: the
detector stays a DETR (fixed queries, set prediction, no NMS). Measured before/after in
`docs/general-detector/accelerators.md`.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from models.box_ops import box_cxcywh_to_xyxy, generalized_box_iou
from models.classes import class_loss

BACKGROUND_WEIGHT = 0.2  # most cells are background; keep them from swamping the door cells


class DenseHead(nn.Module):
    """Per encoder token: logits over (closed, open, background) and 4 distances in 0..1."""

    def __init__(self, d_model: int, num_classes: int = 2):
        super().__init__()
        self.cls = nn.Sequential(nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, num_classes + 1))
        self.ltrb = nn.Sequential(nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, 4))

    def forward(self, memory: Tensor) -> tuple[Tensor, Tensor]:
        """memory [B, HW, d] -> logits [B, HW, K+1], ltrb [B, HW, 4] (image fractions)."""
        return self.cls(memory), self.ltrb(memory).sigmoid()


def cell_centres(mask: Tensor, h: int, w: int) -> tuple[Tensor, Tensor]:
    """Centres of an h x w grid over the padded batch, as fractions of each image's own size.

    mask [B, H, W] (True = padding) -> x, y [B, h*w].
    """
    _, H, W = mask.shape
    ys = (torch.arange(h, device=mask.device) + 0.5) * (H / h)
    xs = (torch.arange(w, device=mask.device) + 0.5) * (W / w)
    cy, cx = torch.meshgrid(ys, xs, indexing="ij")
    valid = ~mask
    heights = valid.any(2).sum(1).clamp(min=1).to(cx.dtype)  # [B]
    widths = valid.any(1).sum(1).clamp(min=1).to(cx.dtype)
    return cx.flatten()[None] / widths[:, None], cy.flatten()[None] / heights[:, None]


def assign(px: Tensor, py: Tensor, boxes: Tensor) -> Tensor:
    """Index of the box each cell learns from (-1 = background).

    px, py [N] cell centres; boxes [M, 4] x1, y1, x2, y2 (fractions). A cell inside several boxes
    takes the smallest (the nearer door in a nested view); a box with no cell centre inside it
    takes its nearest cell, so thin side views still teach something.
    """
    if len(boxes) == 0:
        return torch.full_like(px, -1, dtype=torch.long)
    inside = ((px[:, None] > boxes[:, 0]) & (px[:, None] < boxes[:, 2])
              & (py[:, None] > boxes[:, 1]) & (py[:, None] < boxes[:, 3]))
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    cost = torch.where(inside, area[None, :].expand_as(inside), torch.full_like(area, float("inf"))[None, :])
    centre_x, centre_y = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2
    for k in torch.nonzero(~inside.any(0)).flatten().tolist():
        nearest = ((px - centre_x[k]) ** 2 + (py - centre_y[k]) ** 2).argmin()
        cost[nearest, k] = 0.0
    best_cost, best = cost.min(1)
    return torch.where(torch.isfinite(best_cost), best, torch.full_like(best, -1))


def dense_loss(logits: Tensor, ltrb: Tensor, mask: Tensor, shape: tuple[int, int], targets: list[dict],
               weight_bbox: float = 5.0, weight_giou: float = 2.0) -> Tensor:
    """CE over all real cells + (L1, GIoU) of the boxes the door cells predict.

    logits [B, HW, K+1], ltrb [B, HW, 4] from `DenseHead`; mask [B, H, W]; shape (h, w) of the
    feature map; targets as the set criterion's (boxes cx, cy, w, h in 0..1, labels).
    """
    num_classes = logits.shape[-1] - 1
    px, py = cell_centres(mask, *shape)
    classes = torch.full(logits.shape[:2], num_classes, dtype=torch.long, device=logits.device)
    predicted, wanted = [], []
    for b, t in enumerate(targets):
        boxes = box_cxcywh_to_xyxy(t["boxes"])
        owner = assign(px[b], py[b], boxes)
        door = owner >= 0
        if not door.any():
            continue
        classes[b, door] = t["labels"][owner[door]]
        d = ltrb[b, door]
        x, y = px[b, door], py[b, door]
        predicted.append(torch.stack([x - d[:, 0], y - d[:, 1], x + d[:, 2], y + d[:, 3]], dim=1))
        wanted.append(boxes[owner[door]])
    weight = torch.ones(num_classes + 1, device=logits.device)
    weight[-1] = BACKGROUND_WEIGHT
    # Cells that fall on padding carry no image: leave them out of the class loss.
    real = (px <= 1) & (py <= 1)
    loss = class_loss(logits[real], classes[real], weight)
    if predicted:
        predicted_boxes, wanted_boxes = torch.cat(predicted), torch.cat(wanted)
        n = len(predicted_boxes)
        loss = loss + weight_bbox * F.l1_loss(predicted_boxes, wanted_boxes, reduction="sum") / n
        giou = torch.diag(generalized_box_iou(predicted_boxes, wanted_boxes))
        loss = loss + weight_giou * (1 - giou).sum() / n
    return loss
