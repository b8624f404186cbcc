"""LPIPS plumbing (bench/stats/lpips.py, bench/evaluate.add_lpips) against the ``lpips``
package's own network code on the same weights.

No ImageNet weights are needed: a randomly initialised backbone is saved in torchvision's
checkpoint layout and used by both sides. The ``lpips`` package imports torchvision only for the
backbone class (``torchvision.models.alexnet(pretrained=...).features``); the reference test
hands it a stand-in module whose ``alexnet`` returns that saved backbone, and the package's
own code does the rest (its scaling layer, normalisation, linear heads from its wheel).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types

import numpy as np
import pytest
import torch

from nvsbench.bench.cell.evaluate import add_lpips, read_png, save_png
from nvsbench.bench.stats import lpips as L
from nvsbench.bench.stats.metrics import quantize_uint8

HAVE_LPIPS = importlib.util.find_spec("lpips") is not None
needs_lpips = pytest.mark.skipif(
    not HAVE_LPIPS, reason="the lpips package is not installed (pip install --no-deps lpips)"
)


def _random_backbone(net: str, seed: int = 0) -> dict:
    torch.manual_seed(seed)
    feats = L.backbone_features(net)
    state = {f"features.{k}": v for k, v in feats.state_dict().items()}
    state["classifier.1.weight"] = torch.randn(4, 4)  # ignored, as in torchvision's file
    return state


def _random_heads(net: str, seed: int = 1) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {
        f"lin{k}.model.1.weight": torch.rand(1, c, 1, 1, generator=g)
        for k, c in enumerate(L.CHANNELS[net])
    }


@pytest.fixture
def weights(tmp_path, monkeypatch):
    """A random AlexNet backbone in the torch hub cache under ``$TORCH_HOME`` and the heads
    (the lpips wheel's own where installed, random otherwise); downloads forbidden."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    for var in (L.ENV_BACKBONE, L.ENV_HEADS, L.ENV_NET):
        monkeypatch.delenv(var, raising=False)
    ckpt = tmp_path / "torch" / "hub" / "checkpoints" / L.BACKBONE_FILES["alex"]
    ckpt.parent.mkdir(parents=True)
    backbone = _random_backbone("alex")
    torch.save(backbone, ckpt)
    if not HAVE_LPIPS:
        torch.save(_random_heads("alex"), tmp_path / "heads.pth")
        monkeypatch.setenv(L.ENV_HEADS, str(tmp_path / "heads.pth"))

    def no_download(*a, **k):
        raise AssertionError("LPIPS tried to download weights")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", no_download)
    monkeypatch.setattr(torch.hub, "download_url_to_file", no_download)
    return backbone


def _scene_pair(seed=0, size=48):
    """An RGBA object over transparency, its white composite (the protocol's ground truth) and
    a noisy render of it, both uint8 as saved."""
    rng = np.random.default_rng(seed)
    rgb = rng.uniform(0.1, 0.9, (size, size, 3))
    alpha = np.zeros((size, size, 1))
    alpha[size // 4 : 3 * size // 4, size // 5 : 4 * size // 5] = 1.0
    noise = rng.normal(0, 0.08, rgb.shape)
    white = rgb * alpha + (1.0 - alpha)  # composite on white (the protocol)
    black = rgb * alpha  # the same object on black
    gt, pred = quantize_uint8(white), quantize_uint8(np.clip(white + noise, 0, 1))
    return pred, gt, (quantize_uint8(np.clip(black + noise, 0, 1)), quantize_uint8(black))


@pytest.fixture
def reference_lpips(weights, monkeypatch):
    """The lpips package's LPIPS(net='alex', version='0.1') on the saved backbone."""
    if not HAVE_LPIPS:
        pytest.skip("the lpips package is not installed (pip install --no-deps lpips)")

    def alexnet(pretrained=True, **kwargs):
        m = torch.nn.Module()
        m.features = L.backbone_features("alex")
        m.features.load_state_dict(
            {k[len("features.") :]: v for k, v in weights.items() if k.startswith("features.")}
        )
        return m

    tv = types.ModuleType("torchvision")
    tv.models = types.SimpleNamespace(alexnet=alexnet)
    monkeypatch.setitem(sys.modules, "torchvision", tv)
    for name in [n for n in sys.modules if n == "lpips" or n.startswith("lpips.")]:
        monkeypatch.delitem(sys.modules, name)
    lpips = importlib.import_module("lpips")
    ref = lpips.LPIPS(net="alex", version="0.1", verbose=False)
    yield ref
    for name in [n for n in sys.modules if n == "lpips" or n.startswith("lpips.")]:
        sys.modules.pop(name, None)


def _ref_value(ref, pred_uint8, gt_uint8) -> float:
    """The package's documented use on [0, 1] inputs: ``normalize=True`` maps them to [−1, 1]."""

    def t(a):
        return torch.from_numpy(a.astype(np.float32) / 255.0).permute(2, 0, 1)[None]

    with torch.no_grad():
        return float(ref(t(pred_uint8), t(gt_uint8), normalize=True).reshape(()))


def test_matches_the_lpips_package_on_the_same_weights(reference_lpips):
    model, reason = L.load_lpips()
    assert reason is None and model is not None
    for seed in range(3):
        pred, gt, _ = _scene_pair(seed)
        ours = L.lpips_uint8(model, pred, gt)
        ref = _ref_value(reference_lpips, pred, gt)
        assert ours > 0
        assert ours == pytest.approx(ref, rel=1e-5, abs=1e-7)
    assert L.lpips_uint8(model, gt, gt) == pytest.approx(0.0, abs=1e-6)


def test_input_scaling_is_minus_one_to_one(reference_lpips):
    """[−1, 1]: our input is ``2·x/255 − 1``; feeding the package [0, 1] without its
    ``normalize`` flag gives another number, so a wrong scaling would fail the test above."""
    pred, gt, _ = _scene_pair(1)
    x = L.to_lpips_input(gt)
    assert float(x.min()) >= -1.0 and float(x.max()) == 1.0  # white background -> +1
    np.testing.assert_allclose(x[0].permute(1, 2, 0).numpy(), gt / 127.5 - 1.0, atol=1e-6)
    model, _ = L.load_lpips()
    ours = L.lpips_uint8(model, pred, gt)

    def t(a):
        return torch.from_numpy(a.astype(np.float32) / 255.0).permute(2, 0, 1)[None]

    with torch.no_grad():
        unscaled = float(reference_lpips(t(pred), t(gt), normalize=False).reshape(()))
    assert abs(unscaled - ours) > 1e-3 * ours


def test_evaluate_scores_saved_white_composites(reference_lpips, tmp_path):
    """add_lpips reads the saved PNGs (white background as the protocol writes them) and
    records per-view and mean LPIPS equal to the package's on those images; the same object on
    black scores differently, so the background is part of what is checked."""
    views, per_view = [_scene_pair(s) for s in range(2)], []
    for k, (pred, gt, _) in enumerate(views):
        save_png(pred / 255.0, tmp_path / f"render_{k:03d}.png")
        save_png(gt / 255.0, tmp_path / f"gt_{k:03d}.png")
        assert (read_png(tmp_path / f"gt_{k:03d}.png")[0, 0] == 255).all()  # white corner
        per_view.append({"psnr": 0.0})
    out = add_lpips(per_view, tmp_path)
    refs = [_ref_value(reference_lpips, p, g) for p, g, _ in views]
    assert [m["lpips"] for m in per_view] == pytest.approx(refs, rel=1e-5)
    assert out["lpips"] == pytest.approx(float(np.mean(refs)), rel=1e-5)
    assert out["lpips_net"] == "alex" and len(out["lpips_weights"]["backbone_sha256"]) == 64
    on_black = _ref_value(reference_lpips, *views[0][2])
    assert abs(on_black - refs[0]) > 1e-3


def test_null_with_reason_when_weights_are_missing(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty"))
    for var in (L.ENV_BACKBONE, L.ENV_HEADS, L.ENV_NET):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(
        torch.hub, "load_state_dict_from_url", lambda *a, **k: pytest.fail("downloaded")
    )
    model, reason = L.load_lpips()
    assert model is None and "never downloaded" in reason and "alexnet-owt" in reason
    pred, gt, _ = _scene_pair(0)
    save_png(pred / 255.0, tmp_path / "render_000.png")
    save_png(gt / 255.0, tmp_path / "gt_000.png")
    per_view = [{"psnr": 1.0}]
    assert add_lpips(per_view, tmp_path) == {"lpips": None, "lpips_reason": reason}
    assert per_view == [{"psnr": 1.0}]


def test_configured_paths_and_too_small_images(weights, tmp_path, monkeypatch):
    """``$NVSBENCH_LPIPS_BACKBONE`` / ``_HEADS`` name the files directly; images below the
    backbone's minimum give null with the reason, not an exception."""
    torch.save(_random_backbone("alex", seed=5), tmp_path / "b.pth")
    torch.save(_random_heads("alex"), tmp_path / "h.pth")
    monkeypatch.setenv(L.ENV_BACKBONE, str(tmp_path / "b.pth"))
    monkeypatch.setenv(L.ENV_HEADS, str(tmp_path / "h.pth"))
    assert L.weight_files() == (tmp_path / "b.pth", tmp_path / "h.pth")
    model, _ = L.load_lpips()
    assert torch.equal(model.head0, _random_heads("alex")["lin0.model.1.weight"].reshape(-1))
    pred, gt, _ = _scene_pair(0, size=24)
    save_png(pred / 255.0, tmp_path / "render_000.png")
    save_png(gt / 255.0, tmp_path / "gt_000.png")
    out = add_lpips([{}], tmp_path)
    assert out["lpips"] is None and "minimum" in out["lpips_reason"]
    monkeypatch.setenv(L.ENV_NET, "resnet")
    model, reason = L.load_lpips()
    assert model is None and "resnet" in reason
