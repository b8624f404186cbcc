"""A report a reader finishes: the takeaway on top, one line where no verdict can be given,
long tables folded, and none of the defects that made it read as a failure or point at
nothing."""

from __future__ import annotations

import re

from records_helpers import PROTOCOL, record, write_record

from nvsbench.bench.report import html as report_html
from nvsbench.bench.report import tables
from nvsbench.bench.report import writer as report
from nvsbench.bench.report.figures import _font, panel_width_for

VIEWS = [0.0, 0.4, -0.3, 0.2, 0.1, -0.2]


def cell(root, field, integrator, psnr, *, seed=0, train_s=1.0, per_view=True, curve_s=None):
    """An ok record of ``field × integrator`` at ``psnr`` (per-view PSNRs around it), trained
    ``train_s`` s; ``curve_s``: its curve's last checkpoint time."""
    config = {"field": {"name": field}, "integrator": {"name": integrator}, "seed": seed}
    metrics = {"psnr": psnr, "ssim": 0.9}
    if per_view:
        metrics["per_view"] = [{"psnr": psnr + d, "ssim": 0.9} for d in VIEWS]
    fields = {
        "protocol": PROTOCOL,
        "timing": {"train_s": train_s, "render_s_per_image": 0.01},
        "metrics": metrics,
        "eval_counts": {"color_evals_per_ray": 16, "density_evals_per_ray": 16},
    }
    rec = record(field, integrator, config, f"{field}-{integrator}-s{seed}", seed=seed, **fields)
    if curve_s is not None:
        rec["curve"] = [
            {"step": 1, "train_s": 0.1, "psnr": psnr - 5},
            {"step": 10, "train_s": curve_s, "psnr": psnr},
        ]
    write_record(root, rec)


def text_of(results, tmp_path, *args) -> str:
    out = tmp_path / "r.md"
    assert report.main([str(results), "-o", str(out), *args]) == 0
    return out.read_text()


def test_the_takeaway_names_the_best_cell_its_verdict_and_the_fastest(tmp_path):
    results = tmp_path / "results"
    cell(results, "nerf", "quadrature", 22.0, train_s=4.0)
    cell(results, "nerf", "ours_mis", 20.0, train_s=2.0)
    cell(results, "dvgo", "quadrature", 18.0, train_s=0.5)
    text = text_of(results, tmp_path)
    head = text[: text.index("## Provenance")]
    line = next(x for x in head.splitlines() if x.startswith("- `toy`:"))
    assert "best PSNR **nerf × quadrature** 22.00 dB" in line
    assert "runner-up nerf × ours_mis 20.00 dB: the best is ahead beyond noise" in line
    assert "ΔPSNR +2.00 dB" in line
    assert "fastest to train: dvgo × quadrature 0.5 s (18.00 dB)" in line
    # equal runs: not separated; no per-view PSNRs: no verdict claimed
    assert "not separated" in tables.takeaway(_frame(tmp_path, [(21.0, True), (21.0, True)]))
    assert "no paired verdict" in tables.takeaway(_frame(tmp_path, [(21.0, False), (20.0, False)]))


def _frame(tmp_path, cells):
    from nvsbench.bench.report.frame import load_frame

    root = tmp_path / f"f{len(list(tmp_path.iterdir()))}"
    for k, (psnr, pv) in enumerate(cells):
        cell(root, "nerf", f"i{k}", psnr, per_view=pv)
    return load_frame(root)[0]


def test_no_paired_comparisons_no_pointer_to_them(tmp_path):
    results = tmp_path / "results"
    cell(results, "nerf", "quadrature", 22.0, per_view=False)
    cell(results, "nerf", "ours_mis", 20.0, per_view=False)
    text = text_of(results, tmp_path)
    assert "## Paired comparisons" not in text
    assert "comparisons below" not in text and "seed=0,1,2" in text
    cell(results, "nerf", "ours_mis", 20.0)
    cell(results, "nerf", "quadrature", 22.0)
    text = text_of(results, tmp_path)
    assert "## Paired comparisons" in text and "comparisons below" in text


def test_long_tables_fold_in_markdown_and_in_the_page(tmp_path):
    results = tmp_path / "results"
    for k in range(tables.FOLD_ROWS + 2):
        cell(results, f"f{k:02d}", "quadrature", 20.0 + k / 10, curve_s=2.0)
    text = text_of(results, tmp_path, "--at-time", "1,5", "--html")
    at = text.index("PSNR at training time T")
    block = text[at : text.index("</details>", at)]
    assert (
        f"<details><summary>PSNR at each T, every configuration ({tables.FOLD_ROWS + 2} rows)"
        in block
    )
    page = (tmp_path / "r.html").read_text()
    assert re.search(r"<details><summary>PSNR at each T[^<]*</summary>\s*<table", page)
    lines = ["<details><summary>Every pair of `toy` (40 rows)</summary>", "", "</details>"]
    assert "<summary>Every pair of <code>toy</code> (40 rows)</summary>" in (
        report_html.markdown_to_html(lines, {})
    )
    # a short table stays open
    assert tables.fold("| a |\n|--:|\n| 1 |", "x") == ["| a |\n|--:|\n| 1 |", ""]


def test_a_cell_that_finished_early_reads_as_trained_only(tmp_path):
    results = tmp_path / "results"
    cell(results, "nerf", "quadrature", 22.0, curve_s=17.5)
    text = text_of(results, tmp_path, "--at-time", "20")
    assert "trained only 17.5 s" in text and "not reached" not in text


def test_published_numbers_list_only_the_reports_fields(tmp_path):
    results = tmp_path / "results"
    cell(results, "nerf", "quadrature", 22.0)
    cell(results, "dvgo", "quadrature", 21.0)
    text = text_of(results, tmp_path)
    sec = text[text.index("## Published numbers for context") :]
    rows = [x.split("|")[1].strip() for x in sec.splitlines() if x.startswith("| ")][1:]
    assert sorted(rows) == ["dvgo", "nerf"]
    results2 = tmp_path / "other"
    cell(results2, "made_up", "quadrature", 22.0)
    assert "## Published numbers" not in text_of(results2, tmp_path)


def test_one_integrator_per_field_gets_no_heat_map_and_says_why(tmp_path):
    results = tmp_path / "results"
    cell(results, "nerf", "quadrature", 22.0)
    cell(results, "gaussians", "splat", 21.0)
    text = text_of(results, tmp_path)
    assert "PSNR, field × integrator" not in text and "heatmap.png" not in text
    assert "No field × integrator heat map: each field ran one integrator" in text
    cell(results, "nerf", "ours_mis", 21.5)
    assert "PSNR, field × integrator" in text_of(results, tmp_path)


def test_the_page_leaves_no_caption_without_its_figure():
    lines = [
        "Anytime curves, a panel per field (colour: integrator):",
        "",
        "![PSNR vs training seconds](x_files/toy_curves.png)",
        "",
        "Test PSNR against cost, a panel per field (colour: integrator):",
        "",
        "![PSNR vs train time](x_files/toy_psnr_vs_time.png)",
    ]
    page = report_html.markdown_to_html(lines, {})
    assert "Anytime curves, a panel" not in page and "toy_curves.png" not in page
    assert "Test PSNR against cost" in page and "toy_psnr_vs_time.png" in page


def test_image_grid_panel_is_as_wide_as_its_title():
    import numpy as np

    from nvsbench.bench.report.figures import _field_panel

    gt = np.full((16, 16, 3), 255, np.uint8)
    render = gt.copy()
    render[4:8, 4:8] = 0
    panel = _field_panel("gaussians", [("splat", [render])], [gt])
    strip = np.asarray(panel)[:20].min(axis=(0, 2))  # the title's row, darkest per column
    dark = np.nonzero(strip < 128)[0]
    assert len(dark) and dark.max() < panel.width - 6  # the title ends inside the panel
    assert panel.width >= panel_width_for("gaussians: test view 0", _font(12))


def test_a_section_table_names_the_report_cells_it_leaves_out(tmp_path):
    results = tmp_path / "results"
    cell(results, "nerf", "quadrature", 22.0)
    cell(results, "nerf", "ours_mis", 21.0)
    cell(results, "gaussians", "splat", 20.0)
    perf = tmp_path / "perf.md"
    perf.write_text(
        "## Performance (nvs-perf)\n\n| field | integrator | step_ms |\n|:--|:--|--:|\n"
        "| nerf | quadrature | 5 |\n"
    )
    text = text_of(results, tmp_path, "--section", str(perf))
    line = next(x for x in text.splitlines() if x.startswith("Not in this table"))
    assert "gaussians × splat" in line and "nerf × ours_mis" in line
    assert "nerf × quadrature" not in line


def test_psnr_at_time_and_the_late_gain_share_one_table(tmp_path):
    results = tmp_path / "results"
    cell(results, "nerf", "quadrature", 22.0, curve_s=3.0)
    cell(results, "nerf", "ours_mis", 21.0, curve_s=3.0)
    text = text_of(results, tmp_path, "--at-time", "2")
    assert "Still improving" not in text  # no second table of the same rows
    sec = text[text.index("PSNR at training time T") :]
    row = next(x for x in sec.splitlines() if x.startswith("| nerf") and "quadrature" in x)
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2:] == ["17.00", "10", "5.00"]  # at 2 s: the step-1 checkpoint; gain 5 dB


def test_paired_matrices_keep_every_pair_its_interval_and_verdict(tmp_path):
    from nvsbench.bench.report.frame import load_frame

    results = tmp_path / "results"
    for integ, psnr in (("a", 22.0), ("b", 20.0), ("c", 22.0)):
        cell(results, "nerf", integ, psnr)
    cell(results, "dvgo", "a", 25.0)
    ok = load_frame(results)[0]
    text = tables.paired_matrices(ok)
    entries = re.findall(r"([+-]\d+\.\d\d) \[([+-]\d+\.\d\d), ([+-]\d+\.\d\d)\] (\S)", text)
    pairs = list(tables.V.method_pairs(ok))
    assert len(entries) == len(pairs) == 4  # nerf: a-b, a-c, b-c; integrator a: dvgo-nerf
    marks = {m for *_, m in entries}
    assert marks == {"▲", "▼", "≈"}  # a > b, b < c, a ≈ c; dvgo > nerf
    assert "every entry pairs 6 views × seeds" in text
