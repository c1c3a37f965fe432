"""DETR's post-norm encoder-decoder transformer (facebookresearch/detr, models/transformer.py).

Names follow the official checkpoint (`transformer.encoder.layers.N.self_attn`, `linear1`, ...,
`transformer.decoder.norm`). One optional addition, off in `r50`: anchor queries (DAB-DETR
style), where each query's positional embedding is the sine encoding of a box that the decoder
refines layer by layer, so cross-attention looks near the box from the first step.
"""
from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from models.position_encoding import sine_embed_boxes


class MLP(nn.Module):
    """A few fully connected layers with ReLU between them (DETR's box head)."""

    def __init__(self, input_dim: int, hidden_dim: int, output_dim: int, num_layers: int):
        super().__init__()
        dims = [input_dim] + [hidden_dim] * (num_layers - 1)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims, dims[1:] + [output_dim]))

    def forward(self, x: Tensor) -> Tensor:
        for i, layer in enumerate(self.layers):
            x = F.relu(layer(x)) if i < len(self.layers) - 1 else layer(x)
        return x


class TransformerEncoderLayer(nn.Module):
    def __init__(self, d_model: int, nhead: int, dim_feedforward: int, dropout: float):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.dropout = nn.Dropout(dropout)

    def forward(self, src: Tensor, key_padding_mask: Tensor, pos: Tensor) -> Tensor:
        """src, pos: [HW, B, d]; key_padding_mask: [B, HW] -> [HW, B, d]."""
        q = k = src + pos
        src = self.norm1(src + self.dropout(self.self_attn(q, k, src, key_padding_mask=key_padding_mask,
                                                           need_weights=False)[0]))
        ffn = self.linear2(self.dropout(F.relu(self.linear1(src))))
        return self.norm2(src + self.dropout(ffn))


class TransformerDecoderLayer(nn.Module):
    def __init__(self, d_model: int, nhead: int, dim_feedforward: int, dropout: float):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout)
        self.multihead_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.norm3 = nn.LayerNorm(d_model)
        self.dropout = nn.Dropout(dropout)

    def forward(self, tgt: Tensor, memory: Tensor, memory_key_padding_mask: Tensor, pos: Tensor,
                query_pos: Tensor, self_attn_mask: Tensor | None) -> Tensor:
        """tgt, query_pos: [Q, B, d]; memory, pos: [HW, B, d] -> [Q, B, d]."""
        q = k = tgt + query_pos
        attended = self.self_attn(q, k, tgt, attn_mask=self_attn_mask, need_weights=False)[0]
        tgt = self.norm1(tgt + self.dropout(attended))
        attended = self.multihead_attn(tgt + query_pos, memory + pos, memory,
                                       key_padding_mask=memory_key_padding_mask, need_weights=False)[0]
        tgt = self.norm2(tgt + self.dropout(attended))
        ffn = self.linear2(self.dropout(F.relu(self.linear1(tgt))))
        return self.norm3(tgt + self.dropout(ffn))


class TransformerEncoder(nn.Module):
    def __init__(self, layer: TransformerEncoderLayer, num_layers: int):
        super().__init__()
        self.layers = nn.ModuleList(copy.deepcopy(layer) for _ in range(num_layers))

    def forward(self, src: Tensor, key_padding_mask: Tensor, pos: Tensor) -> Tensor:
        for layer in self.layers:
            src = layer(src, key_padding_mask, pos)
        return src


class TransformerDecoder(nn.Module):
    """Returns every layer's (normed) output for the auxiliary losses.

    With anchor queries, `ref_point_head` turns each query's anchor box into its positional
    embedding and `box_refine` (the detector's box head, set by DETR) moves the anchor after
    each layer.
    """

    def __init__(self, layer: TransformerDecoderLayer, num_layers: int, d_model: int, anchor_queries: bool):
        super().__init__()
        self.layers = nn.ModuleList(copy.deepcopy(layer) for _ in range(num_layers))
        self.norm = nn.LayerNorm(d_model)
        self.d_model = d_model
        self.ref_point_head = MLP(2 * d_model, d_model, d_model, 2) if anchor_queries else None
        self.box_refine: nn.Module | None = None

    def forward(self, tgt: Tensor, memory: Tensor, memory_key_padding_mask: Tensor, pos: Tensor,
                query_pos: Tensor, self_attn_mask: Tensor | None) -> tuple[Tensor, Tensor | None]:
        """-> hs [L, B, Q, d], and with anchors the boxes per layer [L, B, Q, 4] (cx, cy, w, h)."""
        outputs, boxes = [], []
        anchors = query_pos.sigmoid() if self.ref_point_head is not None else None  # [Q, B, 4]
        for layer in self.layers:
            if anchors is not None:
                query_pos = self.ref_point_head(sine_embed_boxes(anchors, self.d_model // 2))
            tgt = layer(tgt, memory, memory_key_padding_mask, pos, query_pos, self_attn_mask)
            out = self.norm(tgt)
            outputs.append(out)
            if anchors is not None:
                refined = (self.box_refine(out) + torch.logit(anchors, eps=1e-5)).sigmoid()
                boxes.append(refined)
                anchors = refined.detach()  # each layer learns its own step (DAB/Deformable DETR)
        hs = torch.stack(outputs).transpose(1, 2)
        return hs, (torch.stack(boxes).transpose(1, 2) if boxes else None)


class Transformer(nn.Module):
    def __init__(self, d_model: int = 256, nhead: int = 8, num_encoder_layers: int = 6,
                 num_decoder_layers: int = 6, dim_feedforward: int = 2048, dropout: float = 0.1,
                 anchor_queries: bool = False):
        super().__init__()
        self.encoder = TransformerEncoder(
            TransformerEncoderLayer(d_model, nhead, dim_feedforward, dropout), num_encoder_layers)
        self.decoder = TransformerDecoder(
            TransformerDecoderLayer(d_model, nhead, dim_feedforward, dropout), num_decoder_layers,
            d_model, anchor_queries)
        self.d_model = d_model
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def forward(self, src: Tensor, mask: Tensor, query_embed: Tensor, pos_embed: Tensor,
                self_attn_mask: Tensor | None = None) -> tuple[Tensor, Tensor | None, Tensor]:
        """src, pos_embed: [B, d, h, w]; mask: [B, h, w]; query_embed: [Q, d] (or [Q, 4] anchors).

        -> hs [L, B, Q, d], the anchor-refined boxes [L, B, Q, 4] (None without anchors), and
        the encoder's memory [B, hw, d] (what the dense auxiliary loss reads).
        """
        bs = src.shape[0]
        src = src.flatten(2).permute(2, 0, 1)
        pos_embed = pos_embed.flatten(2).permute(2, 0, 1)
        query_pos = query_embed.unsqueeze(1).repeat(1, bs, 1)
        mask = mask.flatten(1)
        memory = self.encoder(src, mask, pos_embed)
        tgt = torch.zeros(query_embed.shape[0], bs, self.d_model, device=src.device, dtype=src.dtype)
        hs, boxes = self.decoder(tgt, memory, mask, pos_embed, query_pos, self_attn_mask)
        return hs, boxes, memory.transpose(0, 1)
