"""splat's compiled CPU backend (``backend=numba``) against the torch route (``backend=torch``).

Random float32 scenes with SH colour, partial tiles, Gaussians behind the camera, pixels that
stop early and empty tiles: images, opacity and depth to 1e-5, every parameter's gradient to
1e-4 relative, the screen-space gradient density control reads; 20 training steps (density
control every step) give the same losses; the same bits at 1 and 2 threads; gradcheck of both
autograd Functions in float64; the threading layer and the missing-package message.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nvsbench.bench.cell.train import make_optimizer, rebuild_optimizer
from nvsbench.methods.camera import Camera
from nvsbench.methods.fields.gaussians import GaussianField
from nvsbench.methods.integrators import splat as S
from nvsbench.methods.integrators import splat_numba as N
from nvsbench.scenes.cameras import look_at

pytest.importorskip("numba")

W, H = 23, 18  # 4 divides neither: partial tiles on two sides
FOCAL = 20.0


def camera(w: int = W, h: int = H, eye=(0.0, -3.0, 0.0)) -> Camera:
    return Camera(torch.tensor(look_at(np.array(eye)), dtype=torch.float32), FOCAL, w, h)


def scene(n: int = 80, seed: int = 0, sh_degree: int = 2) -> GaussianField:
    """Random Gaussians, float32, SH up to ``sh_degree`` active; a stack of opaque ones on the
    camera axis (its centre pixels stop early: T would fall below 1e-4), a few behind the
    camera (y < -3), and none in the image's left columns (x < -0.75: empty tiles)."""
    g = torch.Generator().manual_seed(seed)
    means = torch.rand(n, 3, generator=g) * torch.tensor([1.2, 1.2, 1.2]) - 0.6
    means[:, 0] = means[:, 0].clamp_min(-0.3)
    means[:6] = torch.tensor([[0.0, 0.1 * i - 0.2, 0.0] for i in range(6)])  # the stack
    means[6:9, 1] = -3.5  # behind the camera
    torch.manual_seed(seed)
    f = GaussianField(n_init=n, sh_degree=sh_degree)
    with torch.no_grad():
        f.means.copy_(means)
        f.log_scales.copy_(torch.log(0.04 + 0.12 * torch.rand(n, 3, generator=g)))
        f.quats.copy_(torch.randn(n, 4, generator=g))
        opacity = 0.1 + 0.85 * torch.rand(n, generator=g)
        opacity[:6] = 0.97
        f.opacity_logits.copy_(torch.log(opacity / (1 - opacity)))
        f.sh_dc.copy_(torch.randn(n, 3, 1, generator=g))
        f.sh_rest.copy_(0.3 * torch.randn(f.sh_rest.shape, generator=g))
    f.active_sh_degree = sh_degree
    return f


def render(field, backend: str, cam: Camera, *, train: bool = False, tile: int = 4):
    return S.Splat(tile=tile, backend=backend).render_image(field, cam, train=train)


def weighted_loss(out, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    w = torch.rand(out.rgb.shape, generator=g)
    v = torch.rand(out.opacity.shape, generator=g)
    return (out.rgb * w).sum() + (out.opacity * v).sum() + 0.1 * (out.depth * v).sum()


def param_grads(field) -> dict:
    return {n: p.grad.clone() for n, p in field.named_parameters()}


def assert_relative(a: torch.Tensor, b: torch.Tensor, tol: float, what: str):
    err = float((a - b).abs().max() / b.abs().max().clamp_min(1e-30))
    assert err <= tol, f"{what}: relative error {err:.2e} > {tol:.0e}"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_image_and_every_gradient_equal_the_torch_route(seed):
    cam = camera()
    field = scene(seed=seed)
    outs, grads = {}, {}
    for backend in ("torch", "numba"):
        field.zero_grad(set_to_none=True)
        out = render(field, backend, cam, train=True)
        weighted_loss(out).backward()
        outs[backend], grads[backend] = out, param_grads(field)
        grads[backend]["means2d"] = field._observed[0].grad.clone()  # density control's input
        grads[backend]["radii"] = field._observed[1].clone()
        field._observed = None
    ref, new = outs["torch"], outs["numba"]
    for name in ("rgb", "opacity", "depth"):
        torch.testing.assert_close(getattr(new, name), getattr(ref, name), rtol=0, atol=1e-5)
    assert new.density_evals == ref.density_evals > 1000
    assert new.extras == ref.extras
    # the cases the scenes were built to contain
    proj = S.project_gaussians(field.means, field.covariances(), cam)
    assert (proj.radii[6:9] == 0).all() and (proj.depths[6:9] < 0).all()  # behind: culled
    stopped = 1 - ref.opacity < 2e-3  # T stopped near 1e-4 (0.03³ ≈ 2.7e-5 without the rule)
    assert stopped.any() and (1 - ref.opacity[stopped] > 9e-5).all()
    assert (ref.opacity.reshape(H, W)[:, :4] == 0).all()  # a column of empty tiles
    r_new, r_ref = grads["numba"]["radii"], grads["torch"]["radii"]
    assert torch.equal(r_new > 0, r_ref > 0)  # the same Gaussians drawn
    torch.testing.assert_close(r_new, r_ref, rtol=1e-5, atol=0)  # density control's radii
    for name, g in grads["torch"].items():
        if name != "radii":
            assert_relative(grads["numba"][name], g, 1e-4, name)


def test_tile_size_does_not_change_the_image():
    cam = camera()
    field = scene(seed=4)
    with torch.no_grad():
        outs = [render(field, "numba", cam, tile=t) for t in (1, 3, 4, 16, 64)]
    for o in outs[1:]:
        torch.testing.assert_close(o.rgb, outs[0].rgb, rtol=0, atol=1e-6)
        assert o.density_evals == outs[0].density_evals


def test_twenty_training_steps_give_the_same_losses():
    """A field trained 20 steps on one view by each backend, density control (clone, split,
    prune, opacity reset) on its schedule at 20 steps: every step's loss to 1e-4."""
    cam = camera(24, 20)
    with torch.no_grad():
        target = render(scene(seed=7), "torch", cam)
        target = (target.rgb + 1 - target.opacity[:, None]).reshape(20, 24, 3)
    losses = {}
    for backend in ("torch", "numba"):
        torch.manual_seed(3)
        field = GaussianField(n_init=150, sh_degree=1, aabb=[[-0.6] * 3, [0.6] * 3])
        opt = make_optimizer(field, 1.6e-4)
        splat = S.Splat(tile=4, backend=backend)
        seen = []
        for step in range(20):
            out = splat.render_image(field, cam, train=True)
            pred = (out.rgb + 1 - out.opacity[:, None]).reshape(20, 24, 3)
            loss = field.image_loss(pred, target)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if field.on_step(step, 20):
                opt = rebuild_optimizer(field, opt, 1.6e-4)
            seen.append(float(loss.detach()))
        losses[backend] = (seen, field.n_gaussians)
    assert losses["numba"][1] == losses["torch"][1] != 150  # density control changed the set
    np.testing.assert_allclose(losses["numba"][0], losses["torch"][0], rtol=1e-4, atol=0)


def test_same_bits_at_one_and_two_threads():
    cam = camera()
    field = scene(seed=5)
    before = torch.get_num_threads()
    runs = []
    try:
        for threads in (1, 2, 1):
            torch.set_num_threads(threads)
            field.zero_grad(set_to_none=True)
            out = render(field, "numba", cam)
            assert N.set_threads() == min(threads, N.numba_threads())
            g = torch.Generator().manual_seed(0)
            grads = torch.autograd.grad(
                (out.rgb, out.opacity, out.depth),
                list(field.parameters()),
                (
                    torch.rand(out.rgb.shape, generator=g),
                    torch.rand(out.opacity.shape, generator=g),
                    torch.rand(out.depth.shape, generator=g),
                ),
            )
            runs.append((out.rgb, out.opacity, out.depth, *grads))
    finally:
        torch.set_num_threads(before)
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            assert torch.equal(a, b)


def test_gradcheck_float64_both_functions():
    cam = camera(9, 7, eye=(0.3, -2.0, 0.2))
    g = torch.Generator().manual_seed(2)
    n = 4
    means = (0.3 * (torch.rand(n, 3, generator=g, dtype=torch.float64) - 0.5)).requires_grad_()
    a = 0.1 * torch.randn(n, 3, 3, generator=g, dtype=torch.float64)
    covs = (a @ a.transpose(1, 2) + 0.01 * torch.eye(3, dtype=torch.float64)).requires_grad_()
    opac = torch.tensor([0.5, 0.7, 0.3, 0.9], dtype=torch.float64)
    cam_args = N._camera_args(cam, torch.float64, 0.2, 0.3)

    def project(m, c):
        return N.ProjectFunction.apply(m, c, opac, cam_args)[:3]

    assert torch.autograd.gradcheck(project, (means, covs), eps=1e-6, atol=1e-6, rtol=1e-5)
    m2, con, dep, _, reach = (
        t.detach() for t in N.ProjectFunction.apply(means, covs, opac, cam_args)
    )
    geo = N._geometry(cam, 4, np.float64)
    colors = torch.rand(n, 3, generator=g, dtype=torch.float64)

    def raster(m2, con, dep, o, c):
        return N.RasterizeFunction.apply(m2, con, dep, o, c, reach, dict(geo))

    inputs = tuple(t.clone().requires_grad_() for t in (m2, con, dep, opac, colors))
    assert torch.autograd.gradcheck(raster, inputs, eps=1e-6, atol=1e-6, rtol=1e-5)


def test_kernels_run_on_workqueue_beside_torch():
    import os

    import numba

    render(scene(n=10), "numba", camera())
    if "NUMBA_THREADING_LAYER" not in os.environ:
        assert numba.threading_layer() == N.THREADING_LAYER == "workqueue"


def test_prepare_compiles_before_training_and_only_for_numba():
    assert S.Splat(backend="torch").prepare() == 0.0
    assert S.Splat(backend="numba").prepare() > 0.0


def test_missing_numba_is_one_line_naming_the_fix(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a)
    )
    with pytest.raises(ValueError, match=r"pip install 'numba>=0.59'.*backend=torch") as e:
        S.Splat(backend="numba")
    assert "\n" not in str(e.value)


def test_default_backend_is_numba_and_refuses_other_devices():
    assert S.Splat().backend == "numba"
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device to refuse")
    field = scene(n=10).cuda()
    with pytest.raises(ValueError, match="backend=numba rasterises on the CPU"):
        render(field, "numba", camera())


def test_floor_of_one_pixel_matches_closed_form():
    """One isotropic Gaussian facing the camera: its centre pixel's α is o · exp(-q) with q
    from the pixel's offset, composited over white."""
    cam = camera(8, 8)
    f = scene(n=10, sh_degree=0)
    with torch.no_grad():
        f.means[:] = torch.tensor([0.0, 0.0, 0.0])
        f.means[1:, 1] = 5.0  # everything else far behind the first
        f.opacity_logits[1:] = -20.0  # and invisible
        f.opacity_logits[0] = math.log(0.6 / 0.4)
        f.log_scales[:] = math.log(0.05)
    out = render(f, "numba", cam)
    proj = S.project_gaussians(f.means, f.covariances(), cam)
    d = torch.tensor([4.5, 4.5]) - proj.means2d[0]
    a, b, c = proj.conics[0]
    q = 0.5 * (a * d[0] ** 2 + 2 * b * d[0] * d[1] + c * d[1] ** 2)
    alpha = 0.6 * torch.exp(-q)
    torch.testing.assert_close(out.opacity[4 * 8 + 4], alpha.detach(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_compiled_covariance_and_colour_equal_the_fields(degree):
    field = scene(n=40, seed=degree, sh_degree=3)
    field.active_sh_degree = degree
    with torch.no_grad():
        field.sh_dc.mul_(3.0)  # some colours clamped at 0 or 1
    centre = torch.tensor([0.3, -3.0, 0.4])
    ref = field.splats(centre)
    new = N.gaussians_splats(field.splat_parameters(), centre)
    torch.testing.assert_close(new.covariances, ref.covariances, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(new.colors, ref.colors, rtol=0, atol=1e-6)
    clamped = (ref.colors == 0) | (ref.colors == 1)
    assert clamped.any() and not clamped.all()
    g = torch.Generator().manual_seed(0)
    w_cov, w_col = torch.randn(40, 3, 3, generator=g), torch.randn(40, 3, generator=g)
    params = [field.means, field.log_scales, field.quats, field.sh_dc, field.sh_rest]
    a = torch.autograd.grad((new.covariances, new.colors), params, (w_cov, w_col))
    b = torch.autograd.grad(
        (ref.covariances, ref.colors), params, (w_cov, w_col), allow_unused=True
    )
    for name, x, y, p in zip(
        ("means", "log_scales", "quats", "sh_dc", "sh_rest"), a, b, params, strict=True
    ):
        if y is None:  # degree 0: the colour does not depend on the direction
            assert name == "means" and degree == 0
            y = torch.zeros_like(p)
        if name == "means" and degree == 0:
            assert torch.equal(x, y)
            continue
        assert_relative(x, y, 1e-5, name)


def test_gradcheck_float64_covariance_and_colour():
    g = torch.Generator().manual_seed(3)
    n = 3
    inputs = (
        torch.randn(n, 3, generator=g, dtype=torch.float64),
        -1.0 + 0.3 * torch.randn(n, 3, generator=g, dtype=torch.float64),
        torch.randn(n, 4, generator=g, dtype=torch.float64),
        0.3 * torch.randn(n, 3, 1, generator=g, dtype=torch.float64),
        0.3 * torch.randn(n, 3, 15, generator=g, dtype=torch.float64),
    )
    inputs = tuple(t.requires_grad_() for t in inputs)
    centre = np.array([0.2, -3.0, 0.5])
    for degree in (1, 3):

        def fn(*args, degree=degree):
            return N.GaussiansFunction.apply(*args, degree, centre)

        assert torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-6, rtol=1e-5)
