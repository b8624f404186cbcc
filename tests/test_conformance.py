"""Conformance of every field × integrator config: the contract of docs/design.md §4.

Parametrised from the configs found in ``configs/field/*.yaml`` and ``configs/integrator/*.yaml``
(or the folder named by ``NVSBENCH_CONFORMANCE_CONFIGS``), so a new config is tested with no test
edited. ``*_paper.yaml`` field configs are left out: paper-scale grids and MLPs take seconds to
minutes a step on a CPU; ``tests/test_configs.py`` still instantiates them.

For every pair: output shapes and ranges (rgb and opacity in [0, 1], depth finite in
[0, far]), finite gradients that reach the parameters, evaluation counts reported and
consistent with the integrator's colour budget. Pairs where the integrator needs a capability
the field lacks (``Integrator.missing_capabilities``) are skipped with that reason. Every field
is fitted with quadrature for a few steps on a tiny generated scene and must end above a PSNR
floor and a margin above its untrained PSNR.

Integrators that draw whole images from a camera (``renders_images``, e.g. ``splat``) have the
same contract on a small image (``test_image_pair_contract``) and fit on whole training views
(``test_short_fit_on_images``).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from nvsbench.bench.cell.data import rays_from_images
from nvsbench.bench.cell.train import step_loss, train_field
from nvsbench.configs import CONFIG_DIR
from nvsbench.methods.camera import Camera
from nvsbench.methods.fields.base import CapabilityError, ExactOpticalDepth
from nvsbench.methods.integrators.opacity_inversion import OursTrapezoid
from nvsbench.methods.rays import Rays
from nvsbench.scenes.cameras import look_at, ray_aabb

CONFIG_ENV = "NVSBENCH_CONFORMANCE_CONFIGS"
AABB = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]
N_RAYS = 6  # rays per contract check: enough for every code path, cheap for every field
RANGE_TOL = 1e-5  # float32 rounding of Σ w ≤ 1 and Σ w c ≤ 1
# The fit: FIT_STEPS steps of FIT_RAYS rays at FIT_N_COLOR quadrature samples per ray, on the
# train rays of lego_brick at 32x32 (8 views), PSNR on 512 of them. Measured (seed 0): untrained
# 8.6-10.2 dB, after the fit 12.0 (ngp) to 18.5 dB (ours_grid15), every field at least 2.5 dB
# better than untrained; floor and gain leave a margin for other CPUs and library versions.
FIT_STEPS = 24
FIT_RAYS = 256
FIT_N_COLOR = 16
FIT_PSNR_FLOOR = 11.0
FIT_MIN_GAIN_DB = 1.5


def config_paths(group: str, root: Path | None = None) -> list[Path]:
    """The configs of ``group`` under ``root`` (default: the env folder or the shipped configs),
    without the paper-scale ``*_paper.yaml``."""
    root = Path(os.environ.get(CONFIG_ENV, CONFIG_DIR)) if root is None else root
    return sorted(p for p in (root / group).glob("*.yaml") if not p.stem.endswith("_paper"))


FIELDS = config_paths("field")
INTEGRATORS = config_paths("integrator")
IMAGE_SIZE = 12  # the image contract's camera: IMAGE_SIZE² pixels


def renders_images(integrator_path: Path) -> bool:
    _, _, integ = build(FIELDS[0], integrator_path)
    return bool(integ.renders_images)


def build(field_path: Path, integrator_path: Path | None = None, seed: int = 0, **integ_kw):
    torch.manual_seed(seed)
    fcfg = OmegaConf.load(field_path)
    field = instantiate(fcfg.impl, aabb=AABB)
    if integrator_path is None:
        return fcfg, field, None
    icfg = OmegaConf.load(integrator_path)
    for k, v in integ_kw.items():
        icfg[k] = v
    return fcfg, field, instantiate(icfg.impl)


def n_color(integrator_path: Path) -> int | None:
    value = OmegaConf.load(integrator_path).n_color
    return None if value is None else int(value)


def box_rays(n: int, seed: int = 0) -> tuple[Rays, torch.Tensor, torch.Tensor]:
    """``n`` rays from a sphere of radius 3 through points near the box centre."""
    g = torch.Generator().manual_seed(seed)
    o = torch.randn(n, 3, generator=g)
    o = 3.0 * o / o.norm(dim=-1, keepdim=True)
    d = 0.3 * torch.randn(n, 3, generator=g) - o
    d = d / d.norm(dim=-1, keepdim=True)
    near, far, _ = ray_aabb(o, d, torch.tensor(AABB))
    return Rays(o, d), near, far


def _check_out(out, n: int, far: torch.Tensor, budget: int) -> None:
    assert out.rgb.shape == (n, 3) and out.opacity.shape == (n,) and out.depth.shape == (n,)
    assert out.n_rays == n
    for name in ("rgb", "opacity", "depth"):
        assert torch.isfinite(getattr(out, name)).all(), name
    assert out.rgb.min() >= -RANGE_TOL and out.rgb.max() <= 1 + RANGE_TOL
    assert out.opacity.min() >= -RANGE_TOL and out.opacity.max() <= 1 + RANGE_TOL
    assert (out.depth >= -RANGE_TOL).all() and (out.depth <= far + RANGE_TOL).all()
    # Counts: reported, positive on rays through the box, within the colour budget.
    assert isinstance(out.density_evals, int) and isinstance(out.color_evals, int)
    assert 0 < out.color_evals <= out.density_evals
    assert out.color_evals <= n * budget
    for aux, aux_opacity in zip(out.aux_rgb, out.aux_opacity, strict=True):
        assert aux.shape == (n, 3) and aux_opacity.shape == (n,)
        assert torch.isfinite(aux).all() and torch.isfinite(aux_opacity).all()


@pytest.mark.parametrize("integrator_path", INTEGRATORS, ids=lambda p: p.stem)
@pytest.mark.parametrize("field_path", FIELDS, ids=lambda p: p.stem)
def test_pair_contract(field_path, integrator_path):
    _, field, integ = build(field_path, integrator_path)
    if integ.renders_images:
        pytest.skip(f"{integrator_path.stem} draws whole images: test_image_pair_contract")
    missing = integ.missing_capabilities(field)
    if missing:
        pytest.skip(f"{integrator_path.stem} needs {missing}, {type(field).__name__} lacks it")
    rays, near, far = box_rays(N_RAYS)
    budget = n_color(integrator_path)
    gen = torch.Generator().manual_seed(0)
    field.train()
    out = integ.render(field, rays, near, far, train=True, generator=gen)
    _check_out(out, N_RAYS, far, budget)
    loss, _ = step_loss(field, out, torch.full((N_RAYS, 3), 0.5))
    loss.backward()
    grads = [p.grad for p in field.parameters() if p.requires_grad and p.grad is not None]
    assert grads, "no parameter received a gradient"
    assert all(torch.isfinite(g).all() for g in grads)
    assert any(bool(g.abs().sum() > 0) for g in grads)
    field.eval()
    with torch.no_grad():
        a = integ.render(field, rays, near, far, train=False)
        b = integ.render(field, rays, near, far, train=False)
    _check_out(a, N_RAYS, far, budget)
    torch.testing.assert_close(a.rgb, b.rgb, rtol=0, atol=0)  # deterministic without train
    assert a.density_evals == b.density_evals and a.color_evals == b.color_evals


@pytest.mark.parametrize("integrator_path", INTEGRATORS, ids=lambda p: p.stem)
@pytest.mark.parametrize("field_path", FIELDS, ids=lambda p: p.stem)
def test_image_pair_contract(field_path, integrator_path):
    """The contract for integrators that draw whole images: a RenderOut over the camera's
    pixels, in range, finite gradients, deterministic, counts per pixel reported."""
    _, field, integ = build(field_path, integrator_path)
    if not integ.renders_images:
        pytest.skip(f"{integrator_path.stem} renders rays: test_pair_contract")
    missing = integ.missing_capabilities(field)
    if missing:
        pytest.skip(f"{integrator_path.stem} needs {missing}, {type(field).__name__} lacks it")
    pose = torch.tensor(look_at(np.array([0.0, -3.0, 1.0])), dtype=torch.float32)
    cam = Camera(pose, 1.2 * IMAGE_SIZE, IMAGE_SIZE, IMAGE_SIZE)
    n = IMAGE_SIZE * IMAGE_SIZE
    field.train()
    out = integ.render_image(field, cam, train=True, generator=torch.Generator().manual_seed(0))
    assert out.rgb.shape == (n, 3) and out.opacity.shape == (n,) and out.depth.shape == (n,)
    assert out.n_rays == n
    for name in ("rgb", "opacity", "depth"):
        assert torch.isfinite(getattr(out, name)).all(), name
    assert out.rgb.min() >= -RANGE_TOL and out.rgb.max() <= 1 + RANGE_TOL
    assert out.opacity.min() >= -RANGE_TOL and out.opacity.max() <= 1 + RANGE_TOL
    assert (out.depth >= -RANGE_TOL).all()
    assert isinstance(out.density_evals, int) and 0 < out.color_evals <= out.density_evals
    loss, _ = step_loss(field, out, torch.full((n, 3), 0.5), (IMAGE_SIZE, IMAGE_SIZE))
    loss.backward()
    grads = [p.grad for p in field.parameters() if p.requires_grad and p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert any(bool(g.abs().sum() > 0) for g in grads)
    field.eval()
    with torch.no_grad():
        a = integ.render_image(field, cam, train=False)
        b = integ.render_image(field, cam, train=False)
    torch.testing.assert_close(a.rgb, b.rgb, rtol=0, atol=0)
    assert a.density_evals == b.density_evals


@pytest.mark.parametrize("field_path", FIELDS, ids=lambda p: p.stem)
def test_exact_opacity_required_names_field_and_integrator(field_path):
    """An integrator that needs ExactOpticalDepth either gets it or says what is missing."""
    _, field, _ = build(field_path)
    integ = OursTrapezoid(n_samples=4, use_exact=True)
    rays, near, far = box_rays(3)
    if not field.point_queries:  # no ray integrator pairs with it (e.g. gaussians, for now)
        assert "PointQueries" in integ.missing_capabilities(field)
        with pytest.raises(CapabilityError, match=type(field).__name__):
            integ.render(field, rays, near, far, train=False)
        return
    if isinstance(field, ExactOpticalDepth):
        assert integ.missing_capabilities(field) == []
        out = integ.render(field, rays, near, far, train=False)
        assert out.extras["exact_opacity"] is True
        return
    assert integ.missing_capabilities(field) == ["ExactOpticalDepth"]
    with pytest.raises(CapabilityError) as e:
        integ.render(field, rays, near, far, train=False)
    msg = str(e.value)
    assert type(field).__name__ in msg and "ours_trapezoid" in msg and "ExactOpticalDepth" in msg


def _psnr(field, integ, data) -> float:
    with torch.no_grad():
        out = integ.render(field, data.rays, data.near, data.far, train=False)
        mse = torch.mean((out.rgb + (1 - out.opacity[:, None]) - data.rgb) ** 2).item()
    return -10.0 * math.log10(max(mse, 1e-12))


@pytest.fixture(scope="module")
def fit_rays(lego_brick_32):
    train = lego_brick_32.split("train")
    data = rays_from_images(train.images, train.poses, train.focal, lego_brick_32.aabb)
    hit = (data.far > data.near).nonzero(as_tuple=True)[0]
    g = torch.Generator().manual_seed(1)
    return data, data.index(hit[torch.randperm(len(hit), generator=g)[:512]])


@pytest.mark.parametrize("field_path", FIELDS, ids=lambda p: p.stem)
def test_short_fit_with_quadrature(field_path, fit_rays):
    data, probe = fit_rays
    quadrature = CONFIG_DIR / "integrator" / "quadrature.yaml"
    fcfg, field, integ = build(field_path, quadrature, n_color=FIT_N_COLOR)
    missing = integ.missing_capabilities(field)
    if missing:
        pytest.skip(f"quadrature needs {missing}, {type(field).__name__} lacks it")
    before = _psnr(field.eval(), integ, probe)
    train_field(
        field,
        integ,
        data,
        steps=FIT_STEPS,
        batch_rays=FIT_RAYS,
        lr=float(fcfg.optim.lr),
        lr_final=float(fcfg.optim.lr_final),
        seed=0,
    )
    after = _psnr(field, integ, probe)
    assert after > FIT_PSNR_FLOOR, f"{field_path.stem}: {after:.2f} dB after the fit"
    assert after > before + FIT_MIN_GAIN_DB, f"{field_path.stem}: {before:.2f} -> {after:.2f} dB"


IMAGE_FIT_STEPS = 80  # whole 32x32 views; measured (gaussians x splat, seed 0): 7.7 -> 15.1 dB


@pytest.mark.parametrize("integrator_path", INTEGRATORS, ids=lambda p: p.stem)
@pytest.mark.parametrize("field_path", FIELDS, ids=lambda p: p.stem)
def test_short_fit_on_images(field_path, integrator_path, fit_rays):
    """Every field an image integrator pairs with fits on whole training views."""
    data, probe = fit_rays
    fcfg, field, integ = build(field_path, integrator_path)
    if not integ.renders_images or integ.missing_capabilities(field):
        pytest.skip(f"{integrator_path.stem} x {field_path.stem}: not an image pair")
    from nvsbench.bench.cell.evaluate import pixel_psnr

    before = pixel_psnr(field, integ, probe)
    train_field(
        field,
        integ,
        data,
        steps=IMAGE_FIT_STEPS,
        batch_rays=1,
        lr=float(fcfg.optim.lr),
        lr_final=float(fcfg.optim.lr_final),
        seed=0,
    )
    after = pixel_psnr(field, integ, probe)
    assert after > FIT_PSNR_FLOOR, f"{field_path.stem}: {after:.2f} dB after the fit"
    assert after > before + FIT_MIN_GAIN_DB, f"{field_path.stem}: {before:.2f} -> {after:.2f} dB"


def test_new_config_is_collected_without_editing_tests(tmp_path):
    """A copy of nerf.yaml under a new name in a config folder is collected by this suite."""
    for group in ("field", "integrator"):
        (tmp_path / group).mkdir()
    (tmp_path / "field" / "nerf_copy.yaml").write_text((CONFIG_DIR / "field/nerf.yaml").read_text())
    (tmp_path / "integrator" / "quadrature.yaml").write_text(
        (CONFIG_DIR / "integrator/quadrature.yaml").read_text()
    )
    assert [p.stem for p in config_paths("field", tmp_path)] == ["nerf_copy"]
    env = dict(os.environ, **{CONFIG_ENV: str(tmp_path)})
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "--collect-only",
            "-q",
            "-o",
            "addopts=",  # the project's -q would make it -qq: counts instead of test ids
            "-p",
            "no:cacheprovider",
            __file__,
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=Path(__file__).parent,
        check=False,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "test_pair_contract[nerf_copy-quadrature]" in res.stdout
    assert "test_short_fit_with_quadrature[nerf_copy]" in res.stdout
    assert "[nerf-" not in res.stdout  # only the folder it was pointed at
