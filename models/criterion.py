"""The set criterion (facebookresearch/detr, SetCriterion): Hungarian-matched CE + L1 + GIoU.

A door without a status (models/classes.py) is matched and scored as "any door".

With query groups (Group DETR) each group of `num_queries` is matched and scored on its own and
the group losses are summed, so every ground-truth box supervises `num_groups` queries.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from models.box_ops import box_cxcywh_to_xyxy, generalized_box_iou
from models.classes import class_loss
from models.dense import dense_loss
from models.matcher import HungarianMatcher


class SetCriterion(nn.Module):
    def __init__(self, num_classes: int, matcher: HungarianMatcher, *, eos_coef: float = 0.1,
                 weight_ce: float = 1.0, weight_bbox: float = 5.0, weight_giou: float = 2.0,
                 num_queries: int = 10, aux_loss: bool = False, weight_dense: float = 1.0):
        super().__init__()
        self.weight_dense = weight_dense
        self.num_classes = num_classes
        self.matcher = matcher
        self.weights = {"loss_ce": weight_ce, "loss_bbox": weight_bbox, "loss_giou": weight_giou}
        self.num_queries = num_queries
        self.aux_loss = aux_loss
        empty_weight = torch.ones(num_classes + 1)
        empty_weight[-1] = eos_coef  # the no-object class is down-weighted (0.1 in the paper)
        self.register_buffer("empty_weight", empty_weight)

    def forward(self, outputs: dict, targets: list[dict]) -> dict[str, Tensor]:
        """-> {"loss": weighted total, "loss_ce", "loss_bbox", "loss_giou" (final layer, unweighted)}."""
        num_boxes = max(sum(len(t["labels"]) for t in targets), 1)
        layers = [outputs] + (outputs.get("aux_outputs", []) if self.aux_loss else [])
        total = outputs["pred_logits"].new_zeros(())
        report: dict[str, Tensor] = {}
        for depth, layer in enumerate(layers):
            groups = layer["pred_logits"].shape[1] // self.num_queries
            for g in range(groups):
                part = {k: layer[k][:, g * self.num_queries:(g + 1) * self.num_queries]
                        for k in ("pred_logits", "pred_boxes")}
                losses = self.single(part, targets, num_boxes)
                total = total + sum(self.weights[k] * v for k, v in losses.items())
                if depth == 0 and g == 0:
                    report = losses
        if "dense_outputs" in outputs and self.weight_dense > 0:
            dense = outputs["dense_outputs"]
            loss_dense = dense_loss(dense["logits"], dense["ltrb"], dense["mask"], dense["shape"], targets,
                                    self.weights["loss_bbox"], self.weights["loss_giou"])
            total = total + self.weight_dense * loss_dense
            report = {**report, "loss_dense": loss_dense}
        return {"loss": total, **{k: v.detach() for k, v in report.items()}}

    def single(self, outputs: dict, targets: list[dict], num_boxes: int) -> dict[str, Tensor]:
        """Losses of one set of queries: pred_logits [B, Q, K+1], pred_boxes [B, Q, 4]."""
        indices = self.matcher(outputs, targets)
        logits = outputs["pred_logits"]
        batch_idx = torch.cat([torch.full_like(src, i) for i, (src, _) in enumerate(indices)])
        src_idx = torch.cat([src for src, _ in indices])
        target_classes = torch.full(logits.shape[:2], self.num_classes, dtype=torch.int64, device=logits.device)
        target_classes[batch_idx, src_idx] = torch.cat([t["labels"][j] for t, (_, j) in zip(targets, indices)])
        loss_ce = class_loss(logits.flatten(0, 1), target_classes.flatten(), self.empty_weight)
        src_boxes = outputs["pred_boxes"][batch_idx, src_idx]
        target_boxes = torch.cat([t["boxes"][j] for t, (_, j) in zip(targets, indices)])
        loss_bbox = F.l1_loss(src_boxes, target_boxes, reduction="none").sum() / num_boxes
        giou = torch.diag(generalized_box_iou(box_cxcywh_to_xyxy(src_boxes), box_cxcywh_to_xyxy(target_boxes)))
        loss_giou = (1 - giou).sum() / num_boxes
        return {"loss_ce": loss_ce, "loss_bbox": loss_bbox, "loss_giou": loss_giou}


def build_criterion(num_classes: int, num_queries: int, *, eos_coef: float = 0.1, cost_class: float = 1.0,
                    cost_bbox: float = 5.0, cost_giou: float = 2.0, weight_ce: float = 1.0,
                    weight_bbox: float = 5.0, weight_giou: float = 2.0, aux_loss: bool = False,
                    weight_dense: float = 1.0) -> SetCriterion:
    matcher = HungarianMatcher(cost_class, cost_bbox, cost_giou)
    return SetCriterion(num_classes, matcher, eos_coef=eos_coef, weight_ce=weight_ce, weight_bbox=weight_bbox,
                        weight_giou=weight_giou, num_queries=num_queries, aux_loss=aux_loss,
                        weight_dense=weight_dense)
