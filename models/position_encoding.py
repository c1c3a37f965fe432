"""Sine position encoding of the feature map (DETR's `PositionEmbeddingSine`)."""
from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class PositionEmbeddingSine(nn.Module):
    """The "Attention is all you need" encoding, normalised to the image and applied per axis.

    No parameters: it is a function of the feature map's size (and of the padding mask).
    `offset` is added to each cell's 1-based index before normalising: 0 in the official DETR,
    -0.5 (the cell centre) in Deformable DETR's variant.
    """

    def __init__(self, num_pos_feats: int = 128, temperature: float = 10000.0, offset: float = 0.0):
        super().__init__()
        self.num_pos_feats = num_pos_feats
        self.temperature = temperature
        self.offset = offset
        self.scale = 2 * math.pi

    def forward(self, mask: Tensor) -> Tensor:
        """mask: [B, H, W] bool, True on padding -> [B, 2 * num_pos_feats, H, W]."""
        not_mask = ~mask
        y_embed = not_mask.cumsum(1, dtype=torch.float32)
        x_embed = not_mask.cumsum(2, dtype=torch.float32)
        eps = 1e-6
        y_embed = (y_embed + self.offset) / (y_embed[:, -1:, :] + eps) * self.scale
        x_embed = (x_embed + self.offset) / (x_embed[:, :, -1:] + eps) * self.scale
        dim_t = torch.arange(self.num_pos_feats, dtype=torch.float32, device=mask.device)
        dim_t = self.temperature ** (2 * torch.div(dim_t, 2, rounding_mode="floor") / self.num_pos_feats)
        pos_x = x_embed[:, :, :, None] / dim_t
        pos_y = y_embed[:, :, :, None] / dim_t
        pos_x = torch.stack((pos_x[..., 0::2].sin(), pos_x[..., 1::2].cos()), dim=4).flatten(3)
        pos_y = torch.stack((pos_y[..., 0::2].sin(), pos_y[..., 1::2].cos()), dim=4).flatten(3)
        return torch.cat((pos_y, pos_x), dim=3).permute(0, 3, 1, 2)


def sine_embed_boxes(boxes: Tensor, num_pos_feats: int, temperature: float = 10000.0) -> Tensor:
    """Sine embedding of anchor boxes for anchor queries (DAB-DETR).

    boxes: [..., 4] (cx, cy, w, h) in 0..1 -> [..., 4 * num_pos_feats] ordered (y, x, w, h) so
    that its first half matches the feature map's (y, x) encoding above.
    """
    scale = 2 * math.pi
    dim_t = torch.arange(num_pos_feats, dtype=torch.float32, device=boxes.device)
    dim_t = temperature ** (2 * torch.div(dim_t, 2, rounding_mode="floor") / num_pos_feats)
    parts = []
    for index in (1, 0, 2, 3):
        value = boxes[..., index, None] * scale / dim_t
        parts.append(torch.stack((value[..., 0::2].sin(), value[..., 1::2].cos()), dim=-1).flatten(-2))
    return torch.cat(parts, dim=-1)
