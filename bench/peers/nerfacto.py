"""nerfstudio's ``nerfacto`` on a Blender-format dataset, timed and scored as nvs-bench scores.

A peer on the same work: the same dataset files, the same CPU, one thread per process, and the
same scoring rule as nvs-bench (:mod:`nvsbench.bench.stats.metrics`): renders composited on white,
clamped and quantised to uint8, ground truth (straight-alpha RGBA PNGs) composited on white and
quantised the same way. PSNR is computed here, so nothing is downloaded at run time: nerfacto
builds an LPIPS metric at setup, which would fetch AlexNet weights, and it is replaced by a
placeholder that is never called.

It runs in its own virtual environment, because nerfstudio pins its own torch::

    python3 -m venv PEER_ENV
    PEER_ENV/bin/pip install torch==2.14.1 torchvision==0.29.1 nerfstudio
    nvs-scene scene=lego_truck out=DATA          # or any Blender-format folder
    PEER_ENV/bin/python bench/peers/nerfacto.py --data DATA --out peer_nerfacto.json

It trains nerfacto's own training loop (its callbacks and optimisers, one ``train_iteration``
per step, with Python's, numpy's and torch's generators seeded, so that a run repeats loss for
loss at one seed and thread count) and, off the training clock, renders the test views at the
evaluation steps (geometrically spaced, plus any ``--eval-at``; ``--eval-views`` of the test
views at the intermediate ones, all at the last and wherever those first views reach the
target). It prints a table (step, training seconds, rays/s, test PSNR, views scored) and
writes it as JSON, with the training seconds at which the PSNR over all test views first
reached ``--target`` (25 dB by default).

The settings are nerfacto's, with the changes its documentation gives for Blender scenes
(white background, no scene contraction, uniform initial proposal sampling, fixed near/far, no
camera optimisation: the poses are exact), and the torch implementation of the hash encoding
(tiny-cuda-nn needs a GPU). ``--scale cpu`` additionally shrinks the hash grids and the ray
batch to this harness's scale; the default keeps nerfacto's own sizes.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from pathlib import Path

import numpy as np

UINT8_MAX = 255.0


def quantize_uint8(img: np.ndarray) -> np.ndarray:
    """Float image in [0, 1] → uint8: clamp, round(x · 255), as nvs-bench writes renders."""
    x = np.asarray(img, dtype=np.float64)
    if not np.isfinite(x).all():
        raise ValueError("quantize_uint8: image contains NaN or inf")
    return np.round(np.clip(x, 0.0, 1.0) * UINT8_MAX).astype(np.uint8)


def composite_white(rgba: np.ndarray) -> np.ndarray:
    """Straight-alpha uint8 RGBA ``[H, W, 4]`` on white → float RGB on [0, 1]."""
    x = np.asarray(rgba, dtype=np.float64) / UINT8_MAX
    if x.ndim != 3 or x.shape[-1] not in (3, 4):
        raise ValueError(f"expected an RGB or RGBA image [H, W, 3|4], got {x.shape}")
    if x.shape[-1] == 3:
        return x
    return x[..., :3] * x[..., 3:] + (1.0 - x[..., 3:])


def psnr_uint8(pred: np.ndarray, gt: np.ndarray) -> float:
    """PSNR (dB) of two uint8 images (or stacks), as floats on [0, 1]; inf when equal."""
    if pred.shape != gt.shape:
        raise ValueError(f"psnr: shapes differ, {pred.shape} vs {gt.shape}")
    mse = float(np.mean((pred.astype(np.float64) / UINT8_MAX - gt / UINT8_MAX) ** 2))
    return math.inf if mse == 0.0 else -10.0 * math.log10(mse)


def scores(preds: list[np.ndarray], gts: list[np.ndarray]) -> dict:
    """The test PSNR two ways: the mean over views of each view's PSNR (the records' ``psnr``)
    and one PSNR over all pixels of all views (what an anytime curve on those pixels reads)."""
    per_view = [psnr_uint8(p, g) for p, g in zip(preds, gts, strict=True)]
    return {
        "psnr_mean_over_views": float(np.mean(per_view)),
        "psnr_all_pixels": psnr_uint8(np.stack(preds), np.stack(gts)),
    }


def first_reach(curve: list[dict], key: str, target: float) -> float | None:
    """Training seconds of the first evaluation whose ``key`` is at least ``target``."""
    for row in curve:
        if row[key] >= target:
            return row["train_s"]
    return None


def seed_everything(seed: int) -> None:
    """Seed every generator a nerfacto run draws from. Python's ``random`` is one of them:
    nerfstudio's data loader caches the training images in a ``random.sample`` order, and the
    pixel sampler indexes that stack, so without it two runs at one seed train on different
    batches from the first step (nerfstudio's own ``ns-train`` seeds it too)."""
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def eval_steps(total: int, points: int, extra=()) -> list[int]:
    """``points`` evaluation steps spaced geometrically up to ``total`` (the last included),
    and the steps ``extra`` (those up to ``total``)."""
    if total < 1 or points < 1:
        raise ValueError(f"steps and eval points must be >= 1, got {total}, {points}")
    raw = np.geomspace(min(50, total), total, points)
    return sorted({int(round(s)) for s in raw} | {total} | {e for e in extra if 1 <= e <= total})


def parse_steps(text: str) -> list[int]:
    """``"600,650,700"`` or ``"600:800:25"`` (start:stop:step, stop included) → steps."""
    out = []
    for part in text.split(","):
        if ":" in part:
            a, b, c = (int(x) for x in part.split(":"))
            if c < 1:
                raise ValueError(f"a step range's step must be >= 1, got {part!r}")
            out += list(range(a, b + 1, c))
        elif part.strip():
            out.append(int(part))
    return out


def build_config(data: Path, work: Path, steps: int, near: float, far: float, scale: str):
    from nerfstudio.configs.method_configs import method_configs
    from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManagerConfig
    from nerfstudio.data.dataparsers.blender_dataparser import BlenderDataParserConfig

    config = method_configs["nerfacto"]
    config.output_dir = work
    config.max_num_iterations = steps
    config.machine.device_type = "cpu"
    config.mixed_precision = False
    config.vis = "tensorboard"  # no viewer server; logs go to the work folder
    config.steps_per_eval_batch = config.steps_per_eval_image = config.steps_per_eval_all_images = (
        10**9
    )
    config.steps_per_save = 10**9
    dm = config.pipeline.datamanager
    rays = 1024 if scale == "cpu" else dm.train_num_rays_per_batch
    # the vanilla data manager: the parallel one starts a second process for ray sampling,
    # which would take a core from training on a 1-thread comparison
    config.pipeline.datamanager = VanillaDataManagerConfig(
        dataparser=BlenderDataParserConfig(data=data),
        train_num_rays_per_batch=rays,
        eval_num_rays_per_batch=rays,
    )
    model = config.pipeline.model
    model.implementation = "torch"
    model.background_color = "white"
    model.disable_scene_contraction = True
    model.proposal_initial_sampler = "uniform"
    model.near_plane, model.far_plane = near, far
    model.camera_optimizer.mode = "off"
    model.use_average_appearance_embedding = False
    model.distortion_loss_mult = 0.0
    if scale == "cpu":
        model.max_res = 256
        model.log2_hashmap_size = 17
    return config


def test_views(config) -> tuple[object, list[np.ndarray]]:
    """The dataset's test cameras and their ground truth, quantised on white."""
    from PIL import Image

    parser = config.pipeline.datamanager.dataparser.setup()
    out = parser.get_dataparser_outputs(split="test")
    gts = [quantize_uint8(composite_white(np.asarray(Image.open(f)))) for f in out.image_filenames]
    return out.cameras, gts


def render_views(pipeline, cameras, n_views: int) -> list[np.ndarray]:
    """The first ``n_views`` test views rendered, quantised on white. The generators' states
    are restored afterwards, so that where the evaluations fall cannot change the training."""
    import torch

    py_state, np_state = random.getstate(), np.random.get_state()
    pipeline.eval()
    preds = []
    with torch.random.fork_rng(devices=[]), torch.no_grad():
        for i in range(n_views):
            outputs = pipeline.model.get_outputs_for_camera(cameras[i : i + 1])
            preds.append(quantize_uint8(outputs["rgb"].cpu().numpy()))
    pipeline.train()
    random.setstate(py_state)
    np.random.set_state(np_state)
    return preds


class _NoLPIPS:
    """Stands in for the LPIPS metric nerfacto builds at setup (it downloads AlexNet weights);
    this script scores PSNR itself and never calls it."""

    def __init__(self, *args, **kwargs):
        pass

    def __call__(self, *args, **kwargs):
        raise RuntimeError("LPIPS is not available in the peer run (it would download weights)")

    def to(self, *args, **kwargs):
        return self


def run(args) -> dict:
    import torch
    import torchmetrics.image.lpip
    from nerfstudio.engine.callbacks import TrainingCallbackLocation

    # nerfacto imports it from here inside its setup
    torchmetrics.image.lpip.LearnedPerceptualImagePatchSimilarity = _NoLPIPS

    torch.set_num_threads(args.threads)
    seed_everything(args.seed)
    config = build_config(args.data, args.work, args.steps, args.near, args.far, args.scale)
    cameras, gts = test_views(config)
    trainer = config.setup(local_rank=0, world_size=1)
    trainer.setup()
    rays_per_batch = trainer.pipeline.datamanager.get_train_rays_per_batch()
    evals = set(eval_steps(args.steps, args.eval_points, args.eval_at))
    n_all = cameras.size
    n_some = n_all if args.eval_views is None else min(args.eval_views, n_all)
    curve, train_s = [], 0.0
    print(
        f"{'step':>6} {'train s':>9} {'rays/s':>8} {'PSNR views':>10} {'PSNR pixels':>11} "
        f"{'views':>5}"
    )
    before = TrainingCallbackLocation.BEFORE_TRAIN_ITERATION
    after = TrainingCallbackLocation.AFTER_TRAIN_ITERATION
    for step in range(args.steps):  # Trainer.train's loop, without its viewer and writers
        t0 = time.perf_counter()
        trainer.pipeline.train()
        for cb in trainer.callbacks:
            cb.run_callback_at_location(step, location=before)
        loss, _, _ = trainer.train_iteration(step)
        for cb in trainer.callbacks:
            cb.run_callback_at_location(step, location=after)
        train_s += time.perf_counter() - t0
        if not math.isfinite(float(loss)):
            raise RuntimeError(f"nerfacto diverged at step {step}: loss = {float(loss)}")
        out_of_time = args.max_train_s is not None and train_s > args.max_train_s
        last = step + 1 == args.steps or out_of_time
        if step + 1 in evals or last:
            t1 = time.perf_counter()
            n = n_all if last else n_some
            row = {
                "step": step + 1,
                "train_s": train_s,
                "rays_per_s": (step + 1) * rays_per_batch / train_s,
                "test_views": n,
                **scores(render_views(trainer.pipeline, cameras, n), gts[:n]),
            }
            if n < n_all and row["psnr_all_pixels"] >= args.target:
                # the first views reach the target: score all of them, so that the time to
                # the target is read on the whole test split
                every = render_views(trainer.pipeline, cameras, n_all)
                row.update(test_views=n_all, **scores(every, gts))
            row["eval_s"] = time.perf_counter() - t1
            curve.append(row)
            print(
                f"{row['step']:6d} {row['train_s']:9.1f} {row['rays_per_s']:8.0f} "
                f"{row['psnr_mean_over_views']:10.2f} {row['psnr_all_pixels']:11.2f} "
                f"{row['test_views']:5d}",
                flush=True,
            )
            if last or (args.stop_at_target and row["psnr_all_pixels"] >= args.target):
                break
    return {
        "peer": "nerfstudio nerfacto",
        "nerfstudio": _version("nerfstudio"),
        "torch": torch.__version__,
        "data": str(args.data),
        "scale": args.scale,
        "threads": args.threads,
        "seed": args.seed,
        "rays_per_batch": rays_per_batch,
        "near_far": [args.near, args.far],
        "max_train_s": args.max_train_s,
        "target_db": args.target,
        "seconds_to_target_all_pixels": first_reach(curve, "psnr_all_pixels", args.target),
        "seconds_to_target_mean_over_views": first_reach(
            curve, "psnr_mean_over_views", args.target
        ),
        "curve": curve,
    }


def _version(dist: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def parse(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="Blender-format dataset folder")
    ap.add_argument("--out", type=Path, required=True, help="JSON file for the curve and times")
    ap.add_argument("--work", type=Path, default=Path("outputs/peer_nerfacto"))
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--eval-points", type=int, default=8, help="geometrically spaced evaluations")
    ap.add_argument(
        "--eval-views",
        type=int,
        default=None,
        help="test views scored at the intermediate evaluations (default all; the last "
        "evaluation always scores all)",
    )
    ap.add_argument(
        "--eval-at",
        default="",
        help="more evaluation steps: '600,650' or start:stop:step ranges, e.g. '600:900:25'",
    )
    ap.add_argument(
        "--max-train-s", type=float, default=None, help="stop after this many training seconds"
    )
    ap.add_argument("--target", type=float, default=25.0, help="test PSNR (dB) to time")
    ap.add_argument("--stop-at-target", action="store_true", help="stop once it is reached")
    ap.add_argument("--near", type=float, default=1.2, help="near plane (scene units)")
    ap.add_argument("--far", type=float, default=5.2, help="far plane (scene units)")
    ap.add_argument("--scale", choices=["paper", "cpu"], default="paper")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        a.eval_at = parse_steps(a.eval_at)
    except ValueError as e:
        ap.error(f"--eval-at {a.eval_at!r}: {e}; give steps like 600,650 or 600:900:25")
    for name in ("transforms_train.json", "transforms_test.json"):
        if not (a.data / name).is_file():
            ap.error(f"--data {a.data}: no {name}; give a Blender-format dataset folder")
    if a.steps < 1 or a.eval_points < 1 or a.threads < 1 or (a.eval_views or 1) < 1:
        ap.error("--steps, --eval-points, --eval-views and --threads must be >= 1")
    try:
        a.out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        ap.error(f"--out {a.out}: cannot create its folder ({e.strerror})")
    return a


def main(argv=None) -> int:
    args = parse(argv)
    try:
        import nerfstudio  # noqa: F401
    except ImportError:
        print(
            "nerfacto.py: nerfstudio is not installed in this Python; run it from the peer's own "
            "environment (see the module docstring)",
            file=sys.stderr,
        )
        return 2
    result = run(args)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    reached = result["seconds_to_target_all_pixels"]
    print(f"seconds to {args.target:g} dB (all test pixels): {reached}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
