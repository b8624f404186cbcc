"""nvs-perf's table logic: step ratios against the baseline integrator, warm-up step choice."""

import pandas as pd
import pytest
from omegaconf import OmegaConf

from nvsbench.bench.perf.cli import add_step_ratio, state_note, warm_up_steps


def test_step_ratio_is_per_field_and_compile_variant():
    df = pd.DataFrame(
        {
            "field": ["a", "a", "a", "a", "b", "b"],
            "integrator": ["quadrature", "ours", "quadrature", "ours", "quadrature", "ours"],
            "compiled": [False, False, True, True, False, False],
            "step_ms": [10.0, 20.0, 5.0, 15.0, 4.0, 2.0],
        }
    )
    out = add_step_ratio(df, "quadrature")
    assert out["step_vs_quadrature"].tolist() == [1.0, 2.0, 1.0, 3.0, 1.0, 0.5]


def test_step_ratio_without_baseline_leaves_table_alone():
    df = pd.DataFrame({"field": ["a"], "integrator": ["ours"], "step_ms": [1.0]})
    assert "step_vs_quadrature" not in add_step_ratio(df, "quadrature")


def test_warm_up_steps_from_budget_and_clear_error():
    cfg = OmegaConf.create({"field": {"name": "f", "steps": {"quick": 200, "smoke": 20}}})
    assert warm_up_steps(cfg, 7, None) == 7
    assert warm_up_steps(cfg, 7, "quick") == 200
    with pytest.raises(ValueError, match="no steps.paper.*quick"):
        warm_up_steps(cfg, 0, "paper")


def test_state_note_names_the_state():
    assert "as initialised" in state_note(0, None)
    assert "50 warm-up" in state_note(50, None)
    assert "`quick` budget" in state_note(0, "quick")


def test_a_cell_that_failed_to_prepare_keeps_its_own_error():
    """nvs-perf records a cell whose preparation raised with that error; measuring must skip
    it (it has no field to time) rather than replace the error with a KeyError."""
    from nvsbench.bench.perf.cli import measure_cells

    failed = {"field_name": "ours_grid", "integ_name": "ours_unbiased", "error": "RuntimeError: x"}
    rows = measure_cells([failed], None, steps=1, repeats=1, device="cpu", peak_gflops=1.0)
    assert rows == [
        {
            "field": "ours_grid",
            "integrator": "ours_unbiased",
            "compiled": False,
            "error": "RuntimeError: x",
        }
    ]


def test_the_rasteriser_is_timed_a_training_view_a_step(lego_brick_32):
    """gaussians × splat in nvs-perf's table: a step is one whole view (every pixel's ray),
    its render times drawn from the view's camera."""
    from nvsbench.bench.cell.data import rays_from_images
    from nvsbench.bench.perf import cells as perf
    from nvsbench.bench.perf.cli import untimed_pair

    assert untimed_pair("gaussians", "splat", every=True) is None
    ds = lego_brick_32
    tr = ds.split("train")
    rays = rays_from_images(tr.images, tr.poses, tr.focal, ds.aabb)
    cell = perf.prepare_cell("gaussians", "splat", ds, rays, device="cpu")
    assert cell["batch_rays"] == tr.height * tr.width
    (row,) = perf.measure_cells([cell], ds, steps=1, repeats=2, device="cpu", peak_gflops=1.0)
    assert "error" not in row, row.get("error")
    assert row["step_ms"] > 0 and row["render_ms_64"] > 0 and row["render_ms_128"] > 0
    assert row["train_rays_per_s"] == pytest.approx(tr.height * tr.width / (row["step_ms"] / 1e3))
