"""The nerfacto peer script's scoring is nvs-bench's scoring (it runs where nvsbench is not
installed, so it carries its own copy of the protocol): same quantisation, same compositing,
same PSNR; and its command line fails cleanly. nerfstudio itself is not needed here."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nvsbench.bench.cell.data import composite_background
from nvsbench.bench.stats.metrics import psnr, quantize_uint8

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "peers" / "nerfacto.py"


@pytest.fixture(scope="module")
def peer():
    spec = importlib.util.spec_from_file_location("peer_nerfacto", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_scoring_matches_the_harness(peer):
    rng = np.random.default_rng(0)
    rgba = rng.integers(0, 256, size=(2, 8, 8, 4), dtype=np.uint8)
    pred = rng.random((2, 8, 8, 3)) * 1.2 - 0.1  # outside [0, 1] too: clamped
    ours_gt = [quantize_uint8(composite_background(x.astype(np.float64) / 255.0)) for x in rgba]
    peer_gt = [peer.quantize_uint8(peer.composite_white(x)) for x in rgba]
    assert all(np.array_equal(a, b) for a, b in zip(ours_gt, peer_gt, strict=True))
    preds = [peer.quantize_uint8(p) for p in pred]
    assert all(np.array_equal(a, quantize_uint8(p)) for a, p in zip(preds, pred, strict=True))
    s = peer.scores(preds, peer_gt)
    per_view = [psnr(a / 255.0, b / 255.0) for a, b in zip(preds, ours_gt, strict=True)]
    assert s["psnr_mean_over_views"] == pytest.approx(np.mean(per_view), abs=1e-12)
    pooled = psnr(np.concatenate(preds) / 255.0, np.concatenate(ours_gt) / 255.0)
    assert s["psnr_all_pixels"] == pytest.approx(pooled, abs=1e-12)


def test_psnr_textbook_value_and_first_reach(peer):
    a = np.zeros((4, 4, 3), np.uint8)
    b = np.full((4, 4, 3), 51, np.uint8)  # error 0.2 everywhere: PSNR = -10 log10(0.04)
    assert peer.psnr_uint8(a, b) == pytest.approx(13.979400086720377)
    assert peer.psnr_uint8(a, a) == float("inf")
    curve = [{"train_s": 1.0, "p": 20.0}, {"train_s": 2.0, "p": 25.5}, {"train_s": 3.0, "p": 24.0}]
    assert peer.first_reach(curve, "p", 25.0) == 2.0
    assert peer.first_reach(curve, "p", 30.0) is None
    steps = peer.eval_steps(3000, 8)
    assert steps[-1] == 3000 and steps == sorted(set(steps)) and steps[0] >= 1
    more = peer.eval_steps(3000, 8, peer.parse_steps("600:700:50,999,5000"))
    assert set(more) - set(steps) == {600, 650, 700, 999}  # 5000 is past the last step
    with pytest.raises(ValueError):
        peer.parse_steps("600:700:0")


def test_command_line_errors_are_one_line(tmp_path):
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--data", str(tmp_path), "--out", str(tmp_path / "o.json")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "no transforms_train.json" in r.stderr and "Traceback" not in r.stderr


def test_seed_everything_seeds_pythons_random(peer):
    """nerfstudio orders its cached training images with Python's random.sample: a run repeats
    only if that generator is seeded with numpy's and torch's."""
    import random

    import torch

    from nvsbench.bench.cell.train import frozen_rng

    def draws():
        return random.sample(range(100), k=100), np.random.rand(3).tolist(), torch.rand(3).tolist()

    saved = random.getstate()
    try:  # the other tests see the generators as they were
        with frozen_rng(torch.device("cpu")):
            peer.seed_everything(3)
            first = draws()
            random.seed(12345)  # whatever state the process was in
            np.random.seed(12345)
            torch.manual_seed(12345)
            peer.seed_everything(3)
            assert draws() == first
            peer.seed_everything(4)
            other = draws()
            assert all(a != b for a, b in zip(other, first, strict=True))
    finally:
        random.setstate(saved)
