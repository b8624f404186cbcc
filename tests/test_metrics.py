"""Metrics: PSNR against its definition and a hand example, SSIM against a textbook reference."""

import math

import numpy as np
import pytest
from skimage.metrics import structural_similarity

from nvsbench.bench.cell.data import composite_background
from nvsbench.bench.stats.metrics import (
    PROTOCOL,
    gaussian_window,
    image_metrics,
    lpips_available,
    psnr,
    quantize_uint8,
    ssim,
    ssim_reference,
)


def _pair(seed=0, shape=(24, 20, 3), noise=0.1):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(size=shape)
    pred = np.clip(gt + noise * rng.standard_normal(shape), 0, 1)
    return pred, gt


def test_psnr_hand_example():
    # Every pixel off by 0.1: MSE = 0.01, PSNR = 20 dB.
    gt = np.full((4, 4, 3), 0.5)
    assert psnr(gt + 0.1, gt) == pytest.approx(20.0)
    # One channel of one pixel off by 1 among 2*2*3 = 12 values: MSE = 1/12.
    gt = np.zeros((2, 2, 3))
    pred = gt.copy()
    pred[0, 0, 0] = 1.0
    assert psnr(pred, gt) == pytest.approx(10 * math.log10(12))


def test_psnr_definition_and_identity():
    pred, gt = _pair()
    assert psnr(pred, gt) == pytest.approx(-10 * np.log10(np.mean((pred - gt) ** 2)))
    assert psnr(gt, gt) == math.inf


def test_ssim_matches_textbook_reference():
    for seed, noise in [(0, 0.05), (1, 0.2), (2, 0.5)]:
        pred, gt = _pair(seed, noise=noise)
        assert ssim(pred, gt) == pytest.approx(ssim_reference(pred, gt), abs=1e-10)
    # A smooth image and a shifted / darkened copy (structure, luminance and contrast terms).
    y, x = np.mgrid[0:32, 0:32] / 32.0
    gt = np.stack([np.sin(6 * x), np.cos(4 * y), x * y], -1) * 0.5 + 0.5
    pred = np.roll(gt, 2, axis=1) * 0.8
    assert ssim(pred, gt) == pytest.approx(ssim_reference(pred, gt), abs=1e-10)


def test_ssim_identity_and_constant_shift():
    _, gt = _pair()
    assert ssim(gt, gt) == pytest.approx(1.0)
    # Constant images differing by c: only the luminance term is below 1.
    a, b, c1 = 0.3, 0.5, 0.01**2
    expect = (2 * a * b + c1) / (a * a + b * b + c1)
    assert ssim(np.full((16, 16, 3), a), np.full((16, 16, 3), b)) == pytest.approx(expect)


def test_gaussian_window():
    w = gaussian_window()
    assert w.shape == (11, 11)
    assert w.sum() == pytest.approx(1.0)
    assert w[5, 5] == w.max()


def test_quantize_uint8_and_composite():
    x = np.array([-0.2, 0.0, 0.5 / 255, 0.501, 1.0, 1.7])
    np.testing.assert_array_equal(quantize_uint8(x), [0, 0, 0, 128, 255, 255])
    with pytest.raises(ValueError, match="NaN"):
        quantize_uint8(np.array([np.nan]))
    rgba = np.array([[[1.0, 0.0, 0.0, 0.25]]])
    np.testing.assert_allclose(composite_background(rgba), [[[1.0, 0.75, 0.75]]])


def test_image_metrics_from_uint8():
    pred, gt = _pair(3)
    p8, g8 = quantize_uint8(pred), quantize_uint8(gt)
    m = image_metrics(p8, g8)
    assert m["psnr"] == pytest.approx(psnr(p8 / 255.0, g8 / 255.0))
    assert m["ssim"] == pytest.approx(ssim_reference(p8 / 255.0, g8 / 255.0), abs=1e-10)
    with pytest.raises(TypeError, match="uint8"):
        image_metrics(pred, gt)


def test_shape_errors_and_protocol(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="differ in shape"):
        psnr(np.zeros((4, 4, 3)), np.zeros((4, 5, 3)))
    with pytest.raises(ValueError, match=r"\[H, W, 3\]"):
        ssim(np.zeros((16, 16)), np.zeros((16, 16)))
    assert PROTOCOL["name"] == "nvsbench-white-uint8-v1"
    # no backbone weights in an empty torch hub cache: no LPIPS (and nothing is downloaded)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.delenv("NVSBENCH_LPIPS_BACKBONE", raising=False)
    assert lpips_available() is False


def test_ssim_is_the_protocols_sigma_1_5_not_the_modules_constant():
    """The protocol fixes Wang et al.'s window: 11 taps, sigma 1.5. References written with the
    literal values (not the module's constants) pin it: a window with another sigma (any that
    keeps skimage's 11 taps) changes SSIM and fails here."""
    taps = np.arange(11, dtype=np.float64) - 5.0
    g = np.exp(-(taps**2) / (2 * 1.5**2))
    textbook = np.outer(g, g) / np.outer(g, g).sum()
    np.testing.assert_allclose(gaussian_window(), textbook, rtol=0, atol=1e-15)
    for seed, noise in [(0, 0.05), (4, 0.3)]:
        pred, gt = _pair(seed, shape=(32, 28, 3), noise=noise)
        literal = structural_similarity(
            pred, gt, gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
            data_range=1.0, channel_axis=-1,
        )  # fmt: skip
        assert ssim(pred, gt) == pytest.approx(literal, abs=1e-12)
        assert ssim_reference(pred, gt) == pytest.approx(literal, abs=1e-10)
        # sigma 1.4 is measurably different on this pair: the check above can tell
        other = structural_similarity(
            pred, gt, gaussian_weights=True, sigma=1.4, use_sample_covariance=False,
            data_range=1.0, channel_axis=-1,
        )  # fmt: skip
        assert abs(other - literal) > 1e-4
    assert "sigma=1.5" in PROTOCOL["ssim"]


def test_ssim_accepts_exactly_one_window_and_refuses_less():
    """An 11×11 image is one window (SSIM is that window's value); 10 px is too small."""
    pred, gt = _pair(5, shape=(11, 11, 3), noise=0.2)
    assert ssim(pred, gt) == pytest.approx(ssim_reference(pred, gt), abs=1e-10)
    with pytest.raises(ValueError, match="at least 11px"):
        ssim(pred[:10], gt[:10])
    with pytest.raises(ValueError, match="at least 11px"):
        ssim(pred[:, :10], gt[:, :10])
