"""Person localiser: where the person's root (pelvis centre) is in a full camera frame.

TransFusion needs a crop around the person. With no ROI and no previous skeleton (start, track
loss, a bag loop) the pipeline asks this small network where the root is in each full frame, and
triangulates the views' peaks into a 3D root (C++ person_localiser.cpp), from which the reference
crop box follows.

Input: the frame resized (INTER_AREA) so that its longer side is INPUT_SIZE, at the top left of
an INPUT_SIZE square of zeros, normalised as the pose model (BGR, /255, ImageNet mean/std).
Output: one root heatmap at stride STRIDE; heatmap cell (i, j) is input pixel
(STRIDE*j + (STRIDE-1)/2, STRIDE*i + (STRIDE-1)/2). The C++ runner does the same
(person_localiser.cpp); test_localiser.py pins the geometry.
"""
import json

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from transfusion_pose.model import IMAGENET_MEAN, IMAGENET_STD

INPUT_SIZE = 160
STRIDE = 4
SIGMA = 1.0  # heatmap cells
FORMAT_VERSION = 1
METADATA_FILE = "metadata.json"


def _block(cin, cout, stride=1, dilation=1):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation,
                                   bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class LocaliserNet(nn.Module):
    """A small fully convolutional net: stride 8 features with dilated context (a person is up
    to the whole frame), upsampled to stride 4, one root heatmap channel."""

    def __init__(self, width=32):
        super().__init__()
        w = width
        self.stem = nn.Sequential(_block(3, w // 2, 2), _block(w // 2, w, 2))      # stride 4
        self.down = nn.Sequential(_block(w, 2 * w, 2), _block(2 * w, 2 * w))       # stride 8
        self.context = nn.Sequential(_block(2 * w, 2 * w, dilation=2), _block(2 * w, 2 * w, dilation=4),
                                     _block(2 * w, 2 * w, dilation=8))
        self.fuse = _block(2 * w + w, w)
        self.head = nn.Conv2d(w, 1, 1)
        nn.init.constant_(self.head.bias, -4.0)  # start near "nobody here"

    def forward(self, x):
        s4 = self.stem(x)
        s8 = self.context(self.down(s4))
        up = F.interpolate(s8, size=s4.shape[-2:], mode="nearest")
        return self.head(self.fuse(torch.cat([up, s4], 1)))  # logits [N,1,H/4,W/4]


def letterbox(image, size=INPUT_SIZE):
    """BGR uint8 frame -> (size x size uint8 canvas, scale): resized so the longer side is size,
    at the top left, zeros elsewhere."""
    h, w = image.shape[:2]
    scale = size / max(h, w)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    canvas = np.zeros((size, size, 3), np.uint8)
    canvas[:nh, :nw] = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)
    return canvas, scale


def normalise(canvases):
    """list of letterboxed BGR uint8 canvases -> float32 tensor [N,3,S,S]."""
    x = torch.from_numpy(np.stack(canvases)).permute(0, 3, 1, 2).float().div(255)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (x - mean) / std


def pixel_to_cell(uv, scale):
    """Original-image pixels -> heatmap cell coordinates (continuous)."""
    return (np.asarray(uv, np.float64) * scale - (STRIDE - 1) / 2.0) / STRIDE


def cell_to_pixel(cell, scale):
    return (np.asarray(cell, np.float64) * STRIDE + (STRIDE - 1) / 2.0) / scale


def root_target(uv, scale, inside, size=INPUT_SIZE):
    """Gaussian target [S/4, S/4] at the root's cell, all zeros when the root is not in view."""
    n = size // STRIDE
    if not inside:
        return np.zeros((n, n), np.float32)
    cx, cy = pixel_to_cell(uv, scale)
    ys, xs = np.mgrid[0:n, 0:n]
    return np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * SIGMA ** 2)).astype(np.float32)


def decode_peaks(heatmap, scale, threshold=0.3, max_peaks=3):
    """Local maxima (3x3) of a probability heatmap [h, w] above threshold, best first, as
    (x, y, score) in original-image pixels, refined by a quadratic fit around the peak."""
    hm = np.asarray(heatmap, np.float64)
    padded = np.pad(hm, 1, constant_values=-np.inf)
    windows = np.lib.stride_tricks.sliding_window_view(padded, (3, 3))
    is_max = (hm >= windows.max(axis=(2, 3))) & (hm > threshold)
    ys, xs = np.nonzero(is_max)
    order = np.argsort(-hm[ys, xs])[:max_peaks]
    peaks = []
    for i in order:
        y, x = ys[i], xs[i]
        dx = dy = 0.0
        if 0 < x < hm.shape[1] - 1:
            den = hm[y, x - 1] - 2 * hm[y, x] + hm[y, x + 1]
            dx = 0.5 * (hm[y, x - 1] - hm[y, x + 1]) / den if den < 0 else 0.0
        if 0 < y < hm.shape[0] - 1:
            den = hm[y - 1, x] - 2 * hm[y, x] + hm[y + 1, x]
            dy = 0.5 * (hm[y - 1, x] - hm[y + 1, x]) / den if den < 0 else 0.0
        px, py = cell_to_pixel((x + np.clip(dx, -0.5, 0.5), y + np.clip(dy, -0.5, 0.5)), scale)
        peaks.append((float(px), float(py), float(hm[y, x])))
    return peaks


def focal_loss(logits, target, alpha=2.0, beta=4.0):
    """CenterNet's penalty-reduced focal loss on a Gaussian target (one peak per view at most):
    the positive is the target's peak cell (the root is between cells, so the peak is below 1),
    normalised by the number of peaks (at least 1)."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    peak = target.amax(dim=(-2, -1), keepdim=True)
    pos = ((target >= peak) & (peak > 0)).float()
    pos_loss = -torch.log(p) * (1 - p) ** alpha * pos
    neg_loss = -torch.log(1 - p) * p ** alpha * (1 - target) ** beta * (1 - pos)
    return (pos_loss.sum() + neg_loss.sum()) / pos.sum().clamp(min=1.0)


def export_localiser(model, path, provenance=None):
    """TorchScript trace (input [N,3,S,S] normalised -> sigmoid heatmap [N,1,S/4,S/4]) with
    metadata.json (input size, stride, mean/std, provenance)."""
    model = model.eval()

    class Probabilities(nn.Module):
        def __init__(self, net):
            super().__init__()
            self.net = net

        def forward(self, x):
            return torch.sigmoid(self.net(x))

    example = torch.zeros(1, 3, INPUT_SIZE, INPUT_SIZE)
    with torch.no_grad():
        traced = torch.jit.trace(Probabilities(model).eval(), example, check_trace=False)
    meta = {"format_version": FORMAT_VERSION, "kind": "person_localiser", "input_size": INPUT_SIZE,
            "stride": STRIDE, "color_order": "BGR", "mean": list(IMAGENET_MEAN),
            "std": list(IMAGENET_STD), "provenance": dict(provenance or {})}
    torch.jit.save(traced, path, _extra_files={METADATA_FILE: json.dumps(meta, indent=1)})
    return meta
