"""splat's optional gsplat backend: on a CUDA device with the package installed it draws what
the torch rasteriser draws; elsewhere it says what it needs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_gaussians_splat import random_field

from nvsbench.methods.camera import Camera
from nvsbench.methods.integrators import splat as S
from nvsbench.methods.integrators.splat_gsplat import gsplat_available
from nvsbench.scenes.cameras import look_at


def test_backend_is_checked_and_says_what_it_needs():
    with pytest.raises(ValueError, match="backend must be one of numba, torch, gsplat"):
        S.Splat(backend="cuda")
    why = gsplat_available()
    if why is None:
        pytest.skip("CUDA and gsplat are here: the agreement test covers the backend")
    field = random_field(6, dtype=torch.float32)
    cam = Camera(torch.tensor(look_at(np.array([0.0, -3.0, 0.0])), dtype=torch.float32), 20.0, 8, 8)
    with pytest.raises(RuntimeError, match="integrator.backend=gsplat needs"):
        S.Splat(backend="gsplat").render_image(field, cam, train=False)


@pytest.mark.skipif(gsplat_available() is not None, reason=str(gsplat_available()))
def test_gsplat_agrees_with_the_torch_rasteriser_on_random_gaussians():
    field = random_field(64, seed=3, dtype=torch.float32)
    eye = np.array([0.4, -3.0, 0.3])
    cam = Camera(torch.tensor(look_at(eye), dtype=torch.float32), 48.0, 40, 32)
    with torch.no_grad():
        ours = S.Splat(tile=4, backend="torch").render_image(field, cam, train=False)
        field_gpu = field.to("cuda")
        cam_gpu = Camera(cam.c2w.cuda(), cam.focal, cam.width, cam.height)
        theirs = S.Splat(backend="gsplat").render_image(field_gpu, cam_gpu, train=False)
    for name in ("rgb", "opacity", "depth"):
        a, b = getattr(ours, name), getattr(theirs, name).cpu()
        # the two cut a Gaussian off at 3σ differently (ellipse vs gsplat's bounding extent):
        # pixels agree closely, a few at a splat's rim by up to its α there
        assert (a - b).abs().mean() < 2e-3, name
        assert (a - b).abs().max() < 5e-2, name
