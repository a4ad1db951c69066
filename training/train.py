"""Training loops (PyTorch, CPU, one thread), held-out metrics and ONNX export of the two models."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from kinematics.names import FINGERS
from training.dataset import N_CLASSES, CropSet
from training.nets import upsample_logits
from vision.learned.preprocess import to_input

#: Gaussian radius of a keypoint target, grid cells.
TIP_SIGMA = 1.0


@dataclass
class TrainLog:
    epochs: int
    seconds: float = 0.0
    losses: list[float] = field(default_factory=list)


def _batches(n: int, batch: int, rng: np.random.Generator) -> list[np.ndarray]:
    order = rng.permutation(n)
    return [order[i : i + batch] for i in range(0, n, batch)]


def tip_targets(tips: np.ndarray, grid: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Heatmaps (n, 6, G, G), offsets (n, 2, G, G) and offset weights (n, 1, G, G) from tips (n, 6, 3)."""
    n = len(tips)
    g = np.arange(grid, dtype=np.float32)
    heat = np.zeros((n, 6, grid, grid), np.float32)
    off = np.zeros((n, 2, grid, grid), np.float32)
    wgt = np.zeros((n, 1, grid, grid), np.float32)
    for k in range(n):
        for i in range(6):
            qx, qy, vis = tips[k, i]
            if vis < 0.5:
                continue
            gx = np.exp(-((g - qx) ** 2) / (2 * TIP_SIGMA**2))
            gy = np.exp(-((g - qy) ** 2) / (2 * TIP_SIGMA**2))
            heat[k, i] = np.maximum(heat[k, i], gy[:, None] * gx[None, :])
            cx, cy = int(np.rint(qx)), int(np.rint(qy))
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    x, y = cx + dx, cy + dy
                    if 0 <= x < grid and 0 <= y < grid:
                        off[k, 0, y, x] = qx - x
                        off[k, 1, y, x] = qy - y
                        wgt[k, 0, y, x] = 1.0
            if 0 <= cx < grid and 0 <= cy < grid:
                heat[k, i, cy, cx] = 1.0
    return torch.from_numpy(heat), torch.from_numpy(off), torch.from_numpy(wgt)


def focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss on heatmap logits against Gaussian targets (peaks = 1)."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = target.eq(1.0).float()
    pos_loss = -torch.log(p) * (1 - p) ** 2 * pos
    neg_loss = -torch.log(1 - p) * p**2 * (1 - target) ** 4 * (1 - pos)
    return (pos_loss.sum() + neg_loss.sum()) / pos.sum().clamp(min=1.0)


def train_tipnet(
    net: nn.Module,
    data: CropSet,
    epochs: int,
    seed: int,
    batch: int = 16,
    lr: float = 3e-3,
    log: Callable[[str], None] = print,
) -> TrainLog:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    grid = data.images.shape[1] // 4
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    steps = epochs * ((len(data) + batch - 1) // batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.15)
    out = TrainLog(epochs)
    t0 = time.perf_counter()
    net.train()
    for ep in range(epochs):
        total = 0.0
        for idx in _batches(len(data), batch, rng):
            x = torch.from_numpy(to_input(data.images[idx]))
            heat, off, wgt = tip_targets(data.tips[idx], grid)
            y = net(x)
            loss_h = focal_loss(y[:, :6], heat)
            loss_o = (torch.abs(y[:, 6:8] - off) * wgt).sum() / wgt.sum().clamp(min=1.0)
            loss = loss_h + loss_o
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        out.losses.append(total / len(data))
        log(f"  tips epoch {ep + 1}/{epochs}: loss {out.losses[-1]:.4f} ({time.perf_counter() - t0:.0f} s)")
    out.seconds = time.perf_counter() - t0
    net.eval()
    return out


def train_unet(
    net: nn.Module,
    data: CropSet,
    epochs: int,
    seed: int,
    batch: int = 16,
    lr: float = 3e-3,
    log: Callable[[str], None] = print,
) -> TrainLog:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed + 1)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    steps = epochs * ((len(data) + batch - 1) // batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.15)
    # thin fingers against a large background: weigh the finger classes up
    weight = torch.tensor([0.5] + [2.0] * len(FINGERS) + [1.0])
    out = TrainLog(epochs)
    t0 = time.perf_counter()
    net.train()
    for ep in range(epochs):
        total = 0.0
        for idx in _batches(len(data), batch, rng):
            x = torch.from_numpy(to_input(data.images[idx]))
            cls = torch.from_numpy(data.classes[idx].astype(np.int64))
            mk = torch.from_numpy(data.marker[idx].astype(np.float32) / 255.0)
            y = upsample_logits(net(x), cls.shape[-1])  # a stride-2 output is scored as the detector reads it
            loss = F.cross_entropy(y[:, :N_CLASSES], cls, weight=weight)
            loss = loss + F.binary_cross_entropy_with_logits(
                y[:, N_CLASSES], mk, pos_weight=torch.tensor(3.0)
            )
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        out.losses.append(total / len(data))
        log(
            f"  boundary epoch {ep + 1}/{epochs}: loss {out.losses[-1]:.4f} ({time.perf_counter() - t0:.0f} s)"
        )
    out.seconds = time.perf_counter() - t0
    net.eval()
    return out


@torch.no_grad()
def predict(net: nn.Module, images: np.ndarray, batch: int = 32) -> np.ndarray:
    net.eval()
    outs = [
        net(torch.from_numpy(to_input(images[i : i + batch]))).numpy() for i in range(0, len(images), batch)
    ]
    return np.concatenate(outs)


def seg_metrics(net: nn.Module, data: CropSet) -> dict[str, float]:
    """Held-out IoU per finger class and of the ball channel, at the model's input resolution (a stride-2
    output bilinearly upsampled, as the detector reads it)."""
    size = data.images.shape[1]
    y = upsample_logits(torch.from_numpy(predict(net, data.images)), size).numpy()
    pred = np.argmax(y[:, :N_CLASSES], axis=1)
    out: dict[str, float] = {}
    for i, f in enumerate(FINGERS):
        a, b = pred == 1 + i, data.classes == 1 + i
        out[f"iou_{f}"] = float((a & b).sum() / max(1, (a | b).sum()))
    a, b = y[:, N_CLASSES] > 0, data.marker >= 128
    out["iou_ball"] = float((a & b).sum() / max(1, (a | b).sum()))
    return out


def tip_metrics(y: np.ndarray, data: CropSet, threshold: float = 0.2) -> dict[str, float]:
    """Held-out keypoint figures as the detector reads the heatmaps (local maxima of the strongest
    channel above ``threshold``): recall of visible tips within 1.5 cells, false peaks per crop (a peak
    on a ball hidden to less than half is not false), median error (cells), share named right.
    ``y`` (n, 8, G, G) the model's outputs on ``data``."""
    heat = 1.0 / (1.0 + np.exp(-y[:, :6]))
    strongest = heat.max(axis=1)
    found = missed = false = named = 0
    errs: list[float] = []
    for k in range(len(data)):
        h = strongest[k]
        peak = (h >= F.max_pool2d(torch.from_numpy(h)[None], 3, 1, 1)[0].numpy()) & (h >= threshold)
        ys, xs = np.nonzero(peak)
        pts = np.stack([xs + y[k, 6, ys, xs], ys + y[k, 7, ys, xs]], -1)
        used = np.zeros(len(pts), bool)
        for i in range(6):
            qx, qy, vis = data.tips[k, i]
            d = np.hypot(pts[:, 0] - qx, pts[:, 1] - qy) if len(pts) else np.zeros(0)
            if vis < 0.5:
                used |= d < 1.5
                continue
            j = int(np.argmin(d)) if len(d) else -1
            if j >= 0 and d[j] < 1.5:
                found += 1
                used[j] = True
                errs.append(float(d[j]))
                named += int(np.argmax(heat[k, :, ys[j], xs[j]]) == i)
            else:
                missed += 1
        false += int((~used).sum())
    return {
        "recall": found / max(1, found + missed),
        "false_per_crop": false / max(1, len(data)),
        "median_error_cells": float(np.median(errs)) if errs else float("nan"),
        "named_right": named / max(1, found),
    }


def export_onnx(net: nn.Module, path: str, size: int, metadata: dict[str, str]) -> None:
    """Export to ONNX (torch.export-based exporter) with a dynamic batch axis and metadata props."""
    import onnx

    net.eval()
    x = torch.zeros(2, 3, size, size)
    prog = torch.onnx.export(
        net,
        (x,),
        input_names=["image"],
        output_names=["output"],
        dynamic_shapes={"x": {0: torch.export.Dim("batch", min=1, max=64)}},
        dynamo=True,
        optimize=True,
        verbose=False,
    )
    prog.save(path)
    model = onnx.load(path)
    for k, v in metadata.items():
        prop = model.metadata_props.add()
        prop.key, prop.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, path)
