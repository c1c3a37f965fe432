"""Experiment: the small DETR from scratch, with / without a dense auxiliary loss.

    .venv/bin/python docs/experiments/gd_dense_ablation.py NAME EPOCHS LAMBDA [TRAIN_LIMIT]

The script that produced the "base" / "dense" rows of docs/general-detector/accelerators.md and the interim
general detector (`dense 12 1 1500`): one torch thread, seed 0, TRAIN_LIMIT images drawn from
datasets/sim-v1 buildings 00-07, 150 held-out images of building 08. It keeps the head outside
the model (as first tried); models/dense.py is the same loss built into the model
(`DetrConfig.dense_aux`), so the model here is built with that switch off.
"""
import json, math, sys, time, tempfile
from pathlib import Path
import numpy as np, torch, torch.nn as nn, torch.nn.functional as F
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
torch.set_num_threads(1)
from models.config import get_config
from models.detector import Detector
from models.recipes import general_recipe
from models.data import load_coco_folder
from models.criterion import build_criterion
from models.box_ops import box_cxcywh_to_xyxy, generalized_box_iou
from models.train import make_batch, lr_factor, validate

name, epochs, lam = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
limit = int(sys.argv[4]) if len(sys.argv) > 4 else 1500
data = Path(__file__).resolve().parents[2] / "datasets" / "sim-v1"
train_s = [s for i in range(8) for s in load_coco_folder(data / f"building_{i:02d}")]
train_s = [train_s[i] for i in np.random.default_rng(0).permutation(len(train_s))[:limit]]
for s in train_s:
    s.image = s.rgb()
val_all = load_coco_folder(data / "building_08")
val_s = [val_all[i] for i in np.random.default_rng(1).permutation(len(val_all))[:150]]
for s in val_s:
    s.image = s.rgb()

det = Detector.build(get_config("small").with_(dense_aux=False), seed=0)
model, cfg = det.model, det.config
recipe = general_recipe("small").with_(epochs=epochs)
d = cfg.hidden_dim


class DenseHead(nn.Module):
    """Per encoder token: class (closed, open, background) and distances to the box sides."""
    def __init__(self, d):
        super().__init__()
        self.cls = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, 3))
        self.box = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, 4))

    def forward(self, memory):
        return self.cls(memory), self.box(memory).sigmoid()


head = DenseHead(d)
captured = {}
model.input_proj.register_forward_hook(lambda m, i, o: captured.__setitem__("shape", o.shape))
model.transformer.encoder.register_forward_hook(lambda m, i, o: captured.__setitem__("memory", o))


def dense_loss(mask, targets):
    memory = captured["memory"]  # [HW, B, d]
    B, _, h, w = captured["shape"]
    logits, dist = head(memory.permute(1, 0, 2))  # [B, HW, 3], [B, HW, 4]
    H, W = mask.shape[1:]
    sy, sx = H / h, W / w
    ys = (torch.arange(h) + 0.5) * sy
    xs = (torch.arange(w) + 0.5) * sx
    cy, cx = torch.meshgrid(ys, xs, indexing="ij")
    cls_t = torch.full((B, h * w), 2, dtype=torch.long)
    box_terms, n_pos = [], 0
    for b, t in enumerate(targets):
        valid = ~mask[b]
        ih, iw = int(valid.any(1).sum()), int(valid.any(0).sum())
        px, py = (cx / iw).flatten(), (cy / ih).flatten()
        if len(t["boxes"]) == 0:
            continue
        xyxy = box_cxcywh_to_xyxy(t["boxes"])  # normalised
        inside = (px[:, None] > xyxy[:, 0]) & (px[:, None] < xyxy[:, 2]) & (py[:, None] > xyxy[:, 1]) & (py[:, None] < xyxy[:, 3])
        area = (xyxy[:, 2] - xyxy[:, 0]) * (xyxy[:, 3] - xyxy[:, 1])
        cost = torch.where(inside, area[None, :], torch.full_like(inside, 9.0, dtype=torch.float32))
        for k in range(len(xyxy)):  # every box gets at least its nearest cell
            if not inside[:, k].any():
                bc = t["boxes"][k, :2]
                nearest = ((px - bc[0]) ** 2 + (py - bc[1]) ** 2).argmin()
                cost[nearest, k] = 0.0
        best_cost, best = cost.min(1)
        pos = best_cost < 9.0
        if not pos.any():
            continue
        cls_t[b, pos] = t["labels"][best[pos]]
        g = xyxy[best[pos]]
        dd = dist[b, pos]
        pred = torch.stack([px[pos] - dd[:, 0], py[pos] - dd[:, 1], px[pos] + dd[:, 2], py[pos] + dd[:, 3]], 1)
        l1 = F.l1_loss(pred, g, reduction="sum")
        giou = (1 - torch.diag(generalized_box_iou(pred, g))).sum()
        box_terms.append(5 * l1 + 2 * giou)
        n_pos += int(pos.sum())
    ce = F.cross_entropy(logits.reshape(-1, 3), cls_t.flatten(), weight=torch.tensor([1.0, 1.0, 0.2]))
    box = sum(box_terms) / max(n_pos, 1) if box_terms else logits.new_zeros(())
    return ce + box


crit = build_criterion(cfg.num_classes, cfg.num_queries, eos_coef=recipe.eos_coef, aux_loss=recipe.aux_loss)
params = [p for p in model.parameters() if p.requires_grad] + (list(head.parameters()) if lam > 0 else [])
opt = torch.optim.AdamW(params, lr=recipe.lr, weight_decay=recipe.weight_decay)
steps = math.ceil(len(train_s) / recipe.batch_size)
total = steps * epochs
log = open(f"{name}.jsonl", "w")
t0 = time.time()
for epoch in range(epochs):
    order = np.random.default_rng([0, epoch]).permutation(len(train_s))
    model.train(); head.train()
    losses = []
    for b in range(steps):
        step = epoch * steps + b
        rng = np.random.default_rng([0, epoch, b])
        batch = [train_s[i] for i in order[b * recipe.batch_size:(b + 1) * recipe.batch_size]]
        x, mask, targets = make_batch(batch, recipe, rng, cfg)
        for g in opt.param_groups:
            g["lr"] = recipe.lr * lr_factor(recipe, step, total)
        out = model(x, mask)
        loss = crit(out, targets)["loss"]
        if lam > 0:
            loss = loss + lam * dense_loss(mask, targets)
        opt.zero_grad(); loss.backward()
        torch.nn.utils.clip_grad_norm_(params, recipe.clip_max_norm)
        opt.step()
        losses.append(loss.item())
    val = validate(det, val_s, crit, 8)
    row = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "val": val, "min": round((time.time() - t0) / 60, 2)}
    log.write(json.dumps(row) + "\n"); log.flush()
    det.model.train()
det.save(f"{name}.pt")
