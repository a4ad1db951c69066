"""The two small networks, in PyTorch (training only; the runtime reads their ONNX exports).

Both take a view crop resized to ``(3, S, S)`` float32, RGB scaled to 0..1 (:mod:`vision.learned.preprocess`),
and are fully convolutional, so ``S`` is fixed only by the export.

* :class:`TipNet` — keypoint heatmaps: ``(N, 8, S/4, S/4)``; channels 0..5 the heatmap logits of the
  fingertips F1..F6 (one labelled point each), channels 6..7 the sub-cell offset (x, y) of a tip centre
  from its cell's centre, in cells.
* :class:`BoundaryUNet` — a small U-Net (to S/16): ``(N, 9, S, S)`` (or ``(N, 9, S/2, S/2)`` without the
  sub-pixel head, see the class); channels 0..7 logits of the classes background, F1..F6 (finger
  body and its tip ball), palm (softmax over them), channel 8 the logit of "fingertip ball" (sigmoid,
  overlapping the finger classes). The side boundaries of the fingers are the edges of the finger
  classes. Logits are read bilinearly interpolated to the view's resolution (training scores an S/2
  output so, at S × S).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def _cbr(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class TipNet(nn.Module):
    """Fingertip keypoints at stride 4: six labelled heatmaps and a shared offset field."""

    def __init__(self, width: int = 16) -> None:
        super().__init__()
        w = width
        self.s1 = _cbr(3, w, stride=2)  # S/2
        self.s2 = nn.Sequential(_cbr(w, 2 * w, stride=2), _cbr(2 * w, 2 * w))  # S/4
        self.s3 = nn.Sequential(_cbr(2 * w, 3 * w, stride=2), _cbr(3 * w, 3 * w))  # S/8
        self.s4 = nn.Sequential(_cbr(3 * w, 3 * w, stride=2), _cbr(3 * w, 3 * w))  # S/16: context
        self.u3 = _cbr(6 * w, 3 * w, k=1)
        self.u2 = nn.Sequential(_cbr(5 * w, 2 * w, k=1), _cbr(2 * w, 2 * w))
        self.head = nn.Conv2d(2 * w, 8, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = self.s2(self.s1(x))
        b = self.s3(a)
        c = self.s4(b)
        b = self.u3(torch.cat([b, F.interpolate(c, scale_factor=2.0, mode="nearest")], 1))
        a = self.u2(torch.cat([a, F.interpolate(b, scale_factor=2.0, mode="nearest")], 1))
        return self.head(a)


class BoundaryUNet(nn.Module):
    """A small U-Net: encoder to S/16 (the context that tells one finger from its neighbour), skip
    connections, nearest upsampling.

    ``stride`` 2 drops the full-resolution level (its convolutions, skip and upsampling cost about half
    the run time on a CPU): the input goes straight into a stride-2 convolution and the head sits at
    S/2. With ``shuffle`` the head gives each S/2 cell its 2 × 2 sub-pixels' logits (a 1×1 convolution
    to 4 × 9 channels, then depth-to-space), so the output is at S again and edges can fall between the
    cells of S/2 at almost no cost; without it the output is at S/2, read bilinearly.
    """

    def __init__(self, width: int = 8, stride: int = 2, shuffle: bool = False) -> None:
        super().__init__()
        if stride not in (1, 2):
            raise ValueError(f"output stride must be 1 or 2, got {stride}")
        w = width
        self.stride = stride
        self.e0 = _cbr(3, w) if stride == 1 else None  # S
        self.e1 = nn.Sequential(_cbr(w if stride == 1 else 3, 2 * w, stride=2), _cbr(2 * w, 2 * w))  # S/2
        self.e2 = nn.Sequential(_cbr(2 * w, 4 * w, stride=2), _cbr(4 * w, 4 * w))  # S/4
        self.e3 = nn.Sequential(_cbr(4 * w, 4 * w, stride=2), _cbr(4 * w, 4 * w))  # S/8
        self.e4 = nn.Sequential(_cbr(4 * w, 8 * w, stride=2), _cbr(8 * w, 8 * w))  # S/16
        self.d3 = nn.Sequential(_cbr(12 * w, 4 * w, k=1), _cbr(4 * w, 4 * w))
        self.d2 = nn.Sequential(_cbr(8 * w, 4 * w, k=1), _cbr(4 * w, 4 * w))
        self.d1 = nn.Sequential(_cbr(6 * w, 2 * w, k=1), _cbr(2 * w, 2 * w))
        self.shuffle = shuffle and stride == 2
        if stride == 1:
            self.d0 = nn.Sequential(_cbr(3 * w, w, k=1), _cbr(w, w))
            self.head = nn.Conv2d(w, 9, 1)
        else:
            self.d0 = None
            self.head = nn.Conv2d(2 * w, 9 * 4 if self.shuffle else 9, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x0 = self.e0(x) if self.e0 is not None else x
        x1 = self.e1(x0)
        x2 = self.e2(x1)
        x3 = self.e3(x2)
        x4 = self.e4(x3)
        y = self.d3(torch.cat([x3, F.interpolate(x4, scale_factor=2.0, mode="nearest")], 1))
        y = self.d2(torch.cat([x2, F.interpolate(y, scale_factor=2.0, mode="nearest")], 1))
        y = self.d1(torch.cat([x1, F.interpolate(y, scale_factor=2.0, mode="nearest")], 1))
        if self.d0 is not None:
            y = self.d0(torch.cat([x0, F.interpolate(y, scale_factor=2.0, mode="nearest")], 1))
        y = self.head(y)
        return F.pixel_shuffle(y, 2) if self.shuffle else y


def upsample_logits(y: torch.Tensor, size: int) -> torch.Tensor:
    """Logits (N, C, s, s) → (N, C, size, size), bilinear (pixel centres aligned as cv2.resize does): how
    the detector reads a stride-2 boundary output, so training scores it the same way."""
    if y.shape[-1] == size:
        return y
    return F.interpolate(y, size=(size, size), mode="bilinear", align_corners=False)
