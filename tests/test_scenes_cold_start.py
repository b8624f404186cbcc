"""Scene generation does not import torch: ``nvs-scene`` starts without paying for it, and the
torch ray functions stay reachable through ``scenes.cameras`` for the methods and the bench."""

import subprocess
import sys

import torch

from nvsbench.scenes import camera_rays, cameras

MICRO = {"resolution": 16, "n_train": 2, "n_val": 1, "n_test": 1}


def test_nvs_scene_runs_without_importing_torch(tmp_path):
    out = tmp_path / "out"
    overrides = [f"scene.{k}={v}" for k, v in MICRO.items()]
    argv = ["nvs-scene", "scene=lego_brick", f"out={out}", *overrides]
    # The console script's path: import the CLI, generate a dataset, then look at what got
    # imported on the way.
    code = (
        "import sys; from nvsbench.scenes.cli import main; "
        f"sys.argv = {argv!r}; main(); "
        "print('TORCH_IMPORTED', 'torch' in sys.modules)"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert "lego_brick 16x16, 4 views" in r.stdout
    assert "TORCH_IMPORTED False" in r.stdout, r.stdout
    assert (out / "transforms_train.json").is_file()


def test_torch_ray_functions_are_served_from_cameras():
    assert cameras.generate_rays is camera_rays.generate_rays
    assert cameras.ray_aabb is camera_rays.ray_aabb
    assert cameras.PARALLEL_EPS == camera_rays.PARALLEL_EPS
    o, d = cameras.generate_rays(torch.eye(4), 2, 2, focal=1.0)
    assert torch.allclose(d.norm(dim=-1), torch.ones(2, 2))
    try:
        cameras.no_such_name  # noqa: B018
    except AttributeError as e:
        assert "no_such_name" in str(e)
    else:
        raise AssertionError("unknown attribute did not raise")
