"""LPIPS (Zhang et al. 2018, "The Unreasonable Effectiveness of Deep Features as a Perceptual
Metric", version 0.1) computed from weights already on this machine; nothing is downloaded.

The network is the ``lpips`` package's: an ImageNet backbone (AlexNet by default, or VGG-16) cut
into five ReLU stages, each stage's features normalised to unit length over channels, squared
differences weighted per channel by the package's learned linear heads, averaged over space and
summed over stages. Inputs are RGB on [−1, 1] (the package's convention), shifted and scaled
by its fixed per-channel constants before the backbone.

Two weight files, both read from disk:

- the backbone: torchvision's ImageNet checkpoint in the torch hub cache
  (``$TORCH_HOME/hub/checkpoints/alexnet-owt-7be5be79.pth``, ``torch.hub.get_dir()``), or the
  file named by ``$NVSBENCH_LPIPS_BACKBONE``;
- the linear heads: shipped inside the ``lpips`` wheel (``lpips/weights/v0.1/alex.pth``; the
  package is located, never imported, so its torchvision import does not matter), or the file
  named by ``$NVSBENCH_LPIPS_HEADS``.

Where either is missing, :func:`load_lpips` says why, and records carry ``lpips: null`` with
that reason.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch import nn

ENV_BACKBONE = "NVSBENCH_LPIPS_BACKBONE"
ENV_HEADS = "NVSBENCH_LPIPS_HEADS"
ENV_NET = "NVSBENCH_LPIPS_NET"
DEFAULT_NET = "alex"
VERSION = "0.1"

# torchvision's checkpoint file names (the hub cache keeps the download's name).
BACKBONE_FILES = {"alex": "alexnet-owt-7be5be79.pth", "vgg": "vgg16-397923af.pth"}
# Channels of the five stages and where each stage ends in torchvision's ``features``.
CHANNELS = {"alex": (64, 192, 384, 256, 256), "vgg": (64, 128, 256, 512, 512)}
STAGE_ENDS = {"alex": (2, 5, 8, 10, 12), "vgg": (4, 9, 16, 23, 30)}
# The smallest image side the backbone's strides and pools leave at least one pixel for.
MIN_SIDE = {"alex": 31, "vgg": 16}
# The lpips package's ScalingLayer: (x − shift) / scale on [−1, 1] inputs.
SHIFT = (-0.030, -0.088, -0.188)
SCALE = (0.458, 0.448, 0.450)
EPS = 1e-10  # lpips.normalize_tensor's epsilon

_VGG_LAYOUT = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512)


def backbone_features(net: str) -> nn.Sequential:
    """The backbone's ``features`` with torchvision's module indices (so its checkpoint's
    ``features.<i>.*`` keys load unchanged), up to the last stage LPIPS uses."""
    if net == "alex":
        layers = [
            nn.Conv2d(3, 64, 11, stride=4, padding=2),
            nn.ReLU(inplace=False),
            nn.MaxPool2d(3, stride=2),
            nn.Conv2d(64, 192, 5, padding=2),
            nn.ReLU(inplace=False),
            nn.MaxPool2d(3, stride=2),
            nn.Conv2d(192, 384, 3, padding=1),
            nn.ReLU(inplace=False),
            nn.Conv2d(384, 256, 3, padding=1),
            nn.ReLU(inplace=False),
            nn.Conv2d(256, 256, 3, padding=1),
            nn.ReLU(inplace=False),
        ]
    elif net == "vgg":
        layers, c_in = [], 3
        for v in _VGG_LAYOUT:
            if v == "M":
                layers.append(nn.MaxPool2d(2, stride=2))
            else:
                layers += [nn.Conv2d(c_in, v, 3, padding=1), nn.ReLU(inplace=False)]
                c_in = v
    else:
        raise ValueError(f"lpips: unknown backbone {net!r}; use one of {sorted(CHANNELS)}")
    return nn.Sequential(*layers)


class LPIPS(nn.Module):
    """LPIPS v0.1 distance of image pairs ``[n, 3, H, W]`` on [−1, 1] → ``[n]``.

    ``backbone`` is a torchvision-style state dict (``features.<i>.weight`` / ``.bias``; other
    keys such as the classifier are ignored), ``heads`` the lpips package's
    ``lin<k>.model.1.weight`` tensors ``[1, C_k, 1, 1]``.
    """

    def __init__(self, net: str, backbone: dict, heads: dict):
        super().__init__()
        self.net = net
        self.features = backbone_features(net)
        feats = {k[len("features.") :]: v for k, v in backbone.items() if k.startswith("features.")}
        self.features.load_state_dict(feats, strict=True)
        ws = []
        for k, c in enumerate(CHANNELS[net]):
            w = heads.get(f"lin{k}.model.1.weight")
            if w is None or tuple(w.shape) != (1, c, 1, 1):
                raise ValueError(f"lpips heads: lin{k}.model.1.weight [1, {c}, 1, 1] missing")
            ws.append(w.detach().float().reshape(c))
        for k, w in enumerate(ws):
            self.register_buffer(f"head{k}", w)
        self.register_buffer("shift", torch.tensor(SHIFT).reshape(1, 3, 1, 1))
        self.register_buffer("scale", torch.tensor(SCALE).reshape(1, 3, 1, 1))
        self.requires_grad_(False)
        self.eval()

    def stages(self, x: torch.Tensor) -> list[torch.Tensor]:
        out, start = [], 0
        for end in STAGE_ENDS[self.net]:
            for layer in self.features[start:end]:
                x = layer(x)
            out.append(x)
            start = end
        return out

    def forward(self, x0: torch.Tensor, x1: torch.Tensor) -> torch.Tensor:
        if x0.shape != x1.shape or x0.ndim != 4 or x0.shape[1] != 3:
            raise ValueError(f"lpips: expected two [n, 3, H, W] images, got {x0.shape}, {x1.shape}")
        f0 = self.stages((x0 - self.shift) / self.scale)
        f1 = self.stages((x1 - self.shift) / self.scale)
        total = torch.zeros(x0.shape[0], dtype=x0.dtype, device=x0.device)
        for k, (a, b) in enumerate(zip(f0, f1, strict=True)):
            a = a / (a.pow(2).sum(1, keepdim=True).sqrt() + EPS)
            b = b / (b.pow(2).sum(1, keepdim=True).sqrt() + EPS)
            d = (a - b).pow(2) * getattr(self, f"head{k}").reshape(1, -1, 1, 1)
            total = total + d.sum(1).mean((1, 2))
        return total


def _heads_file(net: str) -> Path | None:
    """The lpips package's own head weights, found without importing the package."""
    spec = importlib.util.find_spec("lpips")
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0]) / "weights" / f"v{VERSION}" / f"{net}.pth"


def weight_files(net: str = DEFAULT_NET) -> tuple[Path, Path]:
    """``(backbone, heads)`` weight files on disk; :class:`FileNotFoundError` naming what is
    missing and where it was looked for (nothing is downloaded)."""
    if net not in CHANNELS:
        raise ValueError(f"{ENV_NET}={net!r}: use one of {sorted(CHANNELS)}")
    env_b = os.environ.get(ENV_BACKBONE)
    backbone = (
        Path(env_b) if env_b else Path(torch.hub.get_dir()) / "checkpoints" / BACKBONE_FILES[net]
    )
    if not backbone.is_file():
        raise FileNotFoundError(
            f"no {net} backbone weights at {backbone} (torch hub cache or ${ENV_BACKBONE}; "
            "never downloaded)"
        )
    env_h = os.environ.get(ENV_HEADS)
    heads = Path(env_h) if env_h else _heads_file(net)
    if heads is None or not heads.is_file():
        where = heads or "the lpips package (not installed)"
        raise FileNotFoundError(
            f"no LPIPS v{VERSION} linear heads at {where} (pip install --no-deps lpips, or "
            f"${ENV_HEADS})"
        )
    return backbone, heads


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@lru_cache(maxsize=4)
def _cached(net: str, backbone: str, heads: str, mtimes: tuple) -> LPIPS:
    def load(p):
        return torch.load(p, map_location="cpu", weights_only=True)

    model = LPIPS(net, load(backbone), load(heads))
    # which weights scored a record: ImageNet's and a random backbone give different numbers
    model.weights = {"backbone_sha256": _sha256(backbone), "heads_sha256": _sha256(heads)}
    return model


def load_lpips(net: str | None = None) -> tuple[LPIPS | None, str | None]:
    """``(model, None)`` when the weights are on disk, else ``(None, why not)``."""
    net = net or os.environ.get(ENV_NET) or DEFAULT_NET
    try:
        b, h = weight_files(net)
        return _cached(net, str(b), str(h), (b.stat().st_mtime, h.stat().st_mtime)), None
    except (FileNotFoundError, ValueError, RuntimeError, OSError) as e:
        return None, str(e)


def to_lpips_input(img_uint8: np.ndarray) -> torch.Tensor:
    """uint8 ``[H, W, 3]`` (as saved, composited on white) → ``[1, 3, H, W]`` on [−1, 1]."""
    a = np.asarray(img_uint8)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[-1] != 3:
        raise TypeError(f"lpips: expected a uint8 [H, W, 3] image, got {a.dtype} {a.shape}")
    x = torch.from_numpy(a.astype(np.float32) / 255.0).permute(2, 0, 1)[None]
    return 2.0 * x - 1.0


@torch.no_grad()
def lpips_uint8(model: LPIPS, pred_uint8: np.ndarray, gt_uint8: np.ndarray) -> float:
    """LPIPS of one view from its saved uint8 images (lower is closer)."""
    h, w = np.asarray(pred_uint8).shape[:2]
    if min(h, w) < MIN_SIDE[model.net]:
        raise ValueError(f"lpips: {h}×{w} images are below the {model.net} backbone's minimum")
    return float(model(to_lpips_input(pred_uint8), to_lpips_input(gt_uint8))[0])
