"""The detector's classes, and doors whose status nobody labelled.

The head has `num_classes + 1` logits: closed (0), open (1), then no-object (last). Real photo
sets often have door boxes without a status; their label is `UNKNOWN_STATUS`. Such a door
teaches "there is a door here" — the probability of closed + open — and nothing about which:
in the matching cost, the set loss and the dense loss alike (the functions below).
"""
from __future__ import annotations

import torch
from torch import Tensor

STATUSES = ("closed", "open")   # index = label, the paper's ids
UNKNOWN_STATUS = -1             # a door box with no status
UNKNOWN_NAME = "door"           # the COCO category name of such boxes


def known(labels: Tensor) -> Tensor:
    """[N] bool: which labels carry a status."""
    return labels != UNKNOWN_STATUS


def target_probability(prob: Tensor, labels: Tensor) -> Tensor:
    """prob [P, K+1] (softmax, last = no-object), labels [T] -> [P, T]: each prediction's
    probability of each target's class; for an unknown status, of any door class."""
    any_door = prob[:, :-1].sum(-1, keepdim=True)
    columns = torch.cat([prob[:, :-1], any_door], dim=1)        # column K = "a door"
    return columns[:, torch.where(known(labels), labels, prob.shape[1] - 1)]


def class_loss(logits: Tensor, classes: Tensor, class_weight: Tensor) -> Tensor:
    """Weighted cross-entropy over predictions, as F.cross_entropy(logits, classes, class_weight)
    when every class is known; an UNKNOWN_STATUS target scores -log(p(closed) + p(open)) with
    weight 1.

    logits [N, K+1]; classes [N] in 0..K (K = no-object) or UNKNOWN_STATUS; class_weight [K+1].
    """
    log_prob = logits.log_softmax(-1)
    is_known = known(classes)
    safe = torch.where(is_known, classes, torch.zeros_like(classes))
    nll = torch.where(is_known, -log_prob.gather(1, safe[:, None])[:, 0], -log_prob[:, :-1].logsumexp(-1))
    weight = torch.where(is_known, class_weight[safe], torch.ones_like(nll))
    return (weight * nll).sum() / weight.sum().clamp(min=1e-12)
