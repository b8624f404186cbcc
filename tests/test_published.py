"""The report's per-scene table beside the papers and its one-line scale comparison, on tiny
hand-written paper files (values chosen so every rank and mean is worked out by hand)."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from nvsbench.bench.stats import published

PAPER = """field: {field}
label: {field} paper
paper: A. Author, {field}
table: Table 1
protocol: white background
budget: {budget}
source: the paper's Table 1
mean: {{psnr: {mean}, ssim: null}}
scenes:
  lego: {{psnr: {lego}, ssim: {ssim}}}
  ship: {{psnr: {ship}}}
"""


@pytest.fixture
def papers_dir(tmp_path):
    # lego, papers: dvgo 34 > nerf 32 (ranks 1, 2); ngp is ours only
    for field, lego, ship, ssim in (("nerf", 32.0, 28.0, 0.95), ("dvgo", 34.0, 29.0, 0.97)):
        text = PAPER.format(field=field, lego=lego, ship=ship, ssim=ssim, mean=30, budget="1 h")
        (tmp_path / f"{field}.yaml").write_text(text)
    return tmp_path


def test_papers_load_in_publication_order_with_their_numbers(papers_dir):
    papers = published.load_papers(papers_dir)
    assert list(papers) == ["nerf", "dvgo"]  # FIELD_ORDER, not alphabetical
    rows = published.per_scene(papers).set_index(["field", "scene"])
    assert rows.loc[("dvgo", "lego"), "psnr"] == 34.0
    assert rows.loc[("nerf", "lego"), "ssim"] == 0.95
    assert math.isnan(rows.loc[("dvgo", "ship"), "ssim"])  # the paper gives none
    assert published.papers_published(papers_dir) == [
        ("nerf", "nerf paper", 30.0, None),
        ("dvgo", "dvgo paper", 30.0, None),
    ]
    (papers_dir / "bad.yaml").write_text(
        PAPER.format(field="bad", lego="high", ship=1, ssim=1, mean=1, budget="x")
    )
    with pytest.raises(published.PublishedError, match="scenes.lego needs a numeric 'psnr'"):
        published.load_papers(papers_dir)


def test_scene_table_ranks_ours_among_the_fields_the_papers_rank(papers_dir):
    papers = published.load_papers(papers_dir)
    # ours on lego: nerf 25 (two seeds: 24 and 26), dvgo 23, ngp 27 (not in the papers)
    ok = pd.DataFrame(
        [
            ("lego", "quadrature", "nerf", 24.0, 0.90),
            ("lego", "quadrature", "nerf", 26.0, 0.92),
            ("lego", "quadrature", "dvgo", 23.0, 0.80),
            ("lego", "quadrature", "ngp", 27.0, 0.95),
        ],
        columns=["scene", "integrator", "field", "psnr", "ssim"],
    )
    table = published.scene_comparison(ok, papers, "lego")
    lines = table.splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == [
        "field",
        "paper PSNR",
        "paper SSIM",
        "paper rank",
        "ours PSNR (quadrature)",
        "ours SSIM (quadrature)",
        "ours rank (quadrature)",
    ]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]
    # sorted by paper rank, the field the papers lack last; ours ranked among dvgo and nerf only
    assert rows[0] == ["dvgo", "34.00", "0.970", "1", "23.00", "0.800", "2"]
    assert rows[1] == ["nerf", "32.00", "0.950", "2", "25.00", "0.910", "1"]
    assert rows[2][0] == "ngp" and rows[2][1] == "–" and rows[2][4] == "27.00"
    assert rows[2][6] == "–"  # no rank: the papers do not rank ngp


def test_scale_line_names_only_the_successful_cells_on_those_scenes():
    def rec(status, scene, res, budget, device="cpu", down=2, n_test=4):
        return {
            "status": status,
            "scene": scene,
            "budget": budget,
            "dataset": {"resolution": res, "n_test": n_test},
            "machine": {"device": device},
            "config": {"scene": {"downscale": down}},
        }

    records = [
        rec("ok", "lego", [400, 400], "short"),
        rec("failed", "lego", [100, 100], "long", device="cuda"),
        rec("ok", "drums", [200, 200], "smoke"),  # another scene
    ]
    line = published._scale_line(records, {"lego"})
    assert line.startswith("Ours: 400×400 px (downscaled ×2), budget short on cpu, 4 test views;")
    assert "100×100" not in line and "long" not in line and "200×200" not in line
    assert "theirs: 800×800, all 200 test views" in line


def test_mean_tau_line_counts_scenes_and_says_when_none_ranks():
    agree = pd.DataFrame(
        {
            "integrator": ["quadrature", "quadrature", "ours"],
            "tau": [1.0, 0.0, math.nan],
        }
    )
    assert published.mean_tau(agree)["quadrature"] == (0.5, 2)
    line = published.mean_tau_line(agree)
    assert line == "ours n/a (no scene with 2 fields both rank); quadrature 0.50 (2 scenes)"
    one = pd.DataFrame({"integrator": ["q"], "tau": [0.25]})
    assert published.mean_tau_line(one) == "q 0.25 (1 scene)"


def test_published_section_has_a_table_per_scene_tau_and_the_sources(papers_dir):
    df = pd.DataFrame(
        [
            ("lego", "quadrature", "nerf", 25.0, 0.9, "ok"),
            ("lego", "quadrature", "dvgo", 26.0, 0.9, "ok"),
            ("ship", "quadrature", "nerf", 20.0, 0.8, "ok"),
            ("ship", "quadrature", "dvgo", 19.0, 0.8, "ok"),
            ("ship", "quadrature", "ngp", 40.0, 0.99, "failed"),
        ],
        columns=["scene", "integrator", "field", "psnr", "ssim", "status"],
    )
    lines = published.published_section(df, [], papers_dir)
    assert lines[0] == "## Ours beside the papers, per scene (NeRF-synthetic)"
    assert [x for x in lines if x.startswith("### `")] == ["### `lego`", "### `ship`"]
    text = "\n".join(lines)
    assert "ngp" not in text  # its only cell failed
    # lego: dvgo > nerf here and there (τ 1); ship: nerf > dvgo here, dvgo > nerf there (τ -1)
    assert "Mean τ over scenes: quadrature 0.00 (2 scenes)" in lines
    assert "| ship    | quadrature   |        2 | -1.00 | nerf > dvgo     |" in text
    assert "- `nerf`: A. Author, nerf; Table 1. 1 h. the paper's Table 1." in lines
    assert lines[-1] == ""
