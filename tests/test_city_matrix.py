"""Every field trains on lego_city with every integrator at the smoke budget (one multirun of
the whole matrix on a tiny render of the scene), and each record is a finite result."""

from __future__ import annotations

import math
import os
import subprocess
import sys

from nvsbench.bench.config.catalog import compatible_pairs
from nvsbench.bench.records.results import STATUS_OK, find_records
from nvsbench.configs import CONFIG_DIR

FIELDS = ["nerf", "nerf_sh", "nsvf", "dvgo", "plenoxels", "ngp", "ours_grid"]
# Every integrator config there is: a new one is covered with no test edited.
INTEGRATORS = sorted(p.stem for p in (CONFIG_DIR / "integrator").glob("*.yaml"))
# lego_city at 16 px: the thin parts are sub-pixel there, but every kind of part (printed,
# glass) still reaches the rays, and each cell takes seconds.
TINY_CITY = [
    "scene=lego_city",
    "scene.resolution=16",
    "scene.n_train=4",
    "scene.n_val=1",
    "scene.n_test=1",
    "budget=smoke",
]


def test_every_field_trains_on_lego_city_with_every_integrator(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "nvsbench.bench.cell.run",
        "-m",
        *TINY_CITY,
        f"field={','.join(FIELDS)}",
        f"integrator={','.join(INTEGRATORS)}",
        "threads=1",
        f"results_dir={tmp_path / 'results'}",
        f"cache_dir={tmp_path / 'cache'}",
    ]
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1200)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    recs, problems = find_records(tmp_path / "results")
    assert not problems, problems
    cells = {(r["field"], r["integrator"]) for r in recs}
    # the pairs whose integrator needs a capability the field lacks (splat: Gaussians) are
    # skipped with their reason, not run
    assert cells == {(f, i) for f in FIELDS for i in INTEGRATORS} & set(compatible_pairs())
    assert {(f, "splat") for f in FIELDS}.isdisjoint(cells)
    for r in recs:
        assert r["scene"] == "lego_city"
        assert r["status"] == STATUS_OK, (r["cell"], r.get("error"))
        assert math.isfinite(r["metrics"]["psnr"]), r["cell"]
        assert r["train"]["steps_done"] == r["config"]["train_steps"]
