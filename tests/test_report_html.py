"""The HTML report (``nvs-report --html``) and the small-multiple figures, on synthetic
records with saved renders; the page is checked in headless Chromium over its DevTools protocol
(bench/report/browser.py): it loads from disk with no console error, a table sorts on a real click,
hovering a curve point reads the cell, and the image comparison switches cells."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from nvsbench.bench.records.results import SCHEMA_VERSION, config_hash, write_json_atomic
from nvsbench.bench.report import browser
from nvsbench.bench.report import writer as report
from nvsbench.bench.report.figures import hardest_box

FIELDS = ("dvgo", "nerf")
INTEGRATORS = ("hierarchical", "ours_trapezoid", "quadrature")
N_VIEWS, SIZE = 5, 24

needs_browser = pytest.mark.skipif(
    browser.unavailable() is not None, reason=f"browser tests: {browser.unavailable()}"
)


def _record(root: Path, field: str, integ: str, quality: float, lpips: float | None) -> None:
    """A cell whose renders are the ground truth plus noise of size ``1 / quality``."""
    rng = np.random.default_rng(abs(hash((field, integ))) % 2**32)
    cell = f"{field}-{integ}-smoke-s0"
    d = root / "toy" / cell
    (d / "renders").mkdir(parents=True)
    per_view = []
    for k in range(N_VIEWS):
        gt = np.full((SIZE, SIZE, 3), 255, np.uint8)
        gt[6:18, 4 + k : 16 + k] = (200, 40, 40)
        noise = rng.normal(0, 40.0 / quality, gt.shape)
        render = np.clip(gt + noise, 0, 255).astype(np.uint8)
        Image.fromarray(gt).save(d / "renders" / f"gt_{k:03d}.png")
        Image.fromarray(render).save(d / "renders" / f"render_{k:03d}.png")
        mse = np.mean((render / 255.0 - gt / 255.0) ** 2)
        per_view.append({"psnr": float(-10 * np.log10(mse)), "ssim": 0.9})
    config = {"field": {"name": field}, "integrator": {"name": integ, "n_color": 16}, "seed": 0}
    metrics = {
        "psnr": float(np.mean([v["psnr"] for v in per_view])),
        "ssim": 0.9,
        "per_view": per_view,
    }
    metrics.update({"lpips": lpips} if lpips is not None else {"lpips": None, "lpips_reason": "x"})
    rec = {
        "schema_version": SCHEMA_VERSION,
        "cell": cell,
        "scene": "toy",
        "field": field,
        "integrator": integ,
        "budget": "smoke",
        "seed": 0,
        "config": config,
        "config_hash": config_hash(config),
        "status": "ok",
        "timing": {"train_s": 2.0 * quality, "render_s_per_image": 0.01},
        "git": {"commit": "0" * 40, "dirty": False},
        "machine": {"device": "cpu"},
        "protocol": {"name": "nvsbench-white-uint8-v1"},
        "versions": {"torch": "x"},
        "metrics": metrics,
        "eval_counts": {"color_evals_per_ray": 16, "density_evals_per_ray": 16},
        "curve": [
            {"step": s, "train_s": 0.1 * s * quality, "psnr": 10 + quality + s / 10}
            for s in (1, 4, 16)
        ],
    }
    write_json_atomic(d / "result.json", rec)


@pytest.fixture(scope="module")
def html_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("html")
    for i, f in enumerate(FIELDS):
        for j, integ in enumerate(INTEGRATORS):
            _record(root / "results", f, integ, 1.0 + i + 0.7 * j, 0.1 * (j + 1) if i else None)
    failed = {
        "schema_version": SCHEMA_VERSION,
        "cell": "nerf-ours_mis-smoke-s0",
        "scene": "toy",
        "field": "nerf",
        "integrator": "ours_mis",
        "seed": 0,
        "config": {},
        "config_hash": config_hash({}),
        "status": "failed",
        "error": "TrainingDiverged: nan",
    }
    write_json_atomic(root / "results" / "toy" / failed["cell"] / "result.json", failed)
    out = root / "reports" / "toy.md"
    assert report.main([str(root / "results"), "-o", str(out), "--html"]) == 0
    return out, out.with_suffix(".html")


def test_html_carries_the_markdown_sections_and_refers_only_to_files_beside_it(html_report):
    md, page = html_report
    text = page.read_text()
    for heading in re.findall(r"^## (.+)$", md.read_text(), flags=re.M):
        assert heading.replace("`", "") in re.sub(r"<[^>]+>", "", text)
    refs = re.findall(r'(?:src|href)="([^"]+)"', text)
    data = json.loads(re.search(r'id="nvs-data">(.*?)</script>', text, re.S).group(1))
    refs += [v for c in data[0]["cells"] for v in c["views"]] + data[0]["gt"]
    assert refs and not [r for r in refs if re.match(r"^[a-z]+://", r)]  # no network
    for r in refs:
        if not r.startswith("data:"):
            assert (page.parent / r).is_file(), r
    assert len(data[0]["cells"]) == len(FIELDS) * len(INTEGRATORS)
    assert len(data[0]["gt"]) == 3


def test_lpips_column_only_when_a_record_has_it(html_report, tmp_path):
    md, _ = html_report
    assert "| LPIPS |" in re.sub(r" +", " ", md.read_text())
    results = tmp_path / "results"
    _record(results, "nerf", "quadrature", 1.0, None)
    _record(results, "nerf", "hierarchical", 2.0, None)
    out = tmp_path / "r.md"
    assert report.main([str(results), "-o", str(out)]) == 0
    assert "LPIPS" not in out.read_text()


def test_heat_map_marks_the_best_and_the_deltas(html_report):
    md, _ = html_report
    text = md.read_text()
    start = text.index("PSNR, field × integrator:")
    rows = [
        ln for ln in text[start:].splitlines() if ln.startswith("| dvgo") or ln.startswith("| nerf")
    ]
    for row in rows[:2]:
        entries = [c.strip() for c in row.strip("|").split("|")][1:]
        assert sum(e.startswith("**") for e in entries) == 1  # one best per field
        deltas = [float(m) for e in entries for m in re.findall(r"\(([-+]\d+\.\d+)\)", e)]
        assert len(deltas) == 2 and all(d <= 0 for d in deltas)
    # the best of each field is its highest-quality integrator: quadrature (noise smallest)
    assert rows[0].rstrip("| ").endswith("**") and "quadrature" in text[start:].splitlines()[2]
    for name in ("curves", "psnr_vs_time", "psnr_vs_samples", "heatmap", "grid"):
        assert (md.parent / "toy_files" / f"toy_{name}.png").stat().st_size > 0


def test_hardest_box_finds_the_window_of_largest_error():
    err = np.zeros((12, 10))
    err[7:10, 2:5] = 1.0
    assert hardest_box([err, 0.5 * err], 3, 3) == (7, 2)
    assert hardest_box([np.zeros((6, 6))], 2, 2) == (0, 0)  # ties: the first window


def test_image_grid_is_one_panel_per_field(html_report):
    """One panel per field (ground truth + one column per integrator, three rows), stacked:
    the height grows with fields, not with cells."""
    md, _ = html_report
    im = Image.open(md.parent / "toy_files" / "toy_grid.png")
    tile = 6 * SIZE  # 24 px views enlarged by an integer factor to at least 128 px
    assert im.width == 52 + (1 + len(INTEGRATORS)) * (tile + 4)  # labels + columns
    assert len(FIELDS) * 3 * tile < im.height < len(FIELDS) * (3 * (tile + 4) + 60)


@needs_browser
def test_page_loads_from_disk_without_console_errors(html_report):
    _, page = html_report
    with browser.Browser() as b:
        b.open(page)
        assert b.console_errors() == []
        broken = b.evaluate(
            "Array.from(document.images).filter(i => !i.complete || !i.naturalWidth)"
            ".map(i => i.src)"
        )
        assert broken == []
        assert b.evaluate("document.querySelectorAll('.curves svg').length") == len(FIELDS)


@needs_browser
def test_a_table_sorts_on_a_header_click(html_report):
    _, page = html_report
    with browser.Browser() as b:
        b.open(page)
        col = b.evaluate(
            "(() => { const t = Array.from(document.querySelectorAll('table.sortable')).find("
            "t => Array.from(t.tHead.rows[0].cells).some(c => c.textContent === 'train s'));"
            " t.id = 'cells'; return Array.from(t.tHead.rows[0].cells)"
            ".findIndex(c => c.textContent === 'PSNR'); })()"
        )
        column = (
            f"Array.from(document.querySelectorAll('#cells tbody tr'))"
            f".map(r => r.cells[{col}].textContent.trim())"
        )
        before = b.evaluate(column)
        values = sorted(float(v) for v in before if v != "nan")
        assert "nan" in before and len(values) == len(FIELDS) * len(INTEGRATORS)  # failed cell
        assert [float(v) for v in before if v != "nan"] != values
        b.click(f"#cells thead th:nth-child({col + 1})")
        after = b.evaluate(column)
        assert [float(v) for v in after[:-1]] == values and after[-1] == "nan"  # missing last
        b.click(f"#cells thead th:nth-child({col + 1})")
        after = b.evaluate(column)
        assert [float(v) for v in after[:-1]] == values[::-1] and after[-1] == "nan"
        assert b.console_errors() == []


@needs_browser
def test_hovering_a_curve_point_reads_its_cell(html_report):
    _, page = html_report
    with browser.Browser() as b:
        b.open(page)
        assert b.evaluate("getComputedStyle(document.getElementById('nvs-tip')).display") == "none"
        b.hover("circle.pt")
        tip = b.evaluate("document.getElementById('nvs-tip').textContent")
        assert b.evaluate("getComputedStyle(document.getElementById('nvs-tip')).display") == "block"
        cell = b.evaluate("document.querySelector('circle.pt').dataset.cell")
        assert tip.startswith(cell) and tip.endswith(" dB") and " s, " in tip


@needs_browser
def test_the_image_comparison_switches_cells_and_views(html_report, tmp_path):
    _, page = html_report
    with browser.Browser() as b:
        b.open(page)
        q = "document.querySelector('.compare')"
        first = b.evaluate(f"{q}.dataset.shown")
        src_b = b.evaluate(f"{q}.querySelector('.cmp-img-b').getAttribute('src')")
        b.evaluate(
            f"(() => {{ const s = {q}.querySelector('.cmp-b');"
            " s.value = Array.from(s.options).find(o => o.text === 'nerf / hierarchical').value;"
            " s.dispatchEvent(new Event('change')); })()"
        )
        b.evaluate(
            f"(() => {{ const s = {q}.querySelector('.cmp-view'); s.value = '2';"
            " s.dispatchEvent(new Event('change')); })()"
        )
        shown = b.evaluate(f"{q}.dataset.shown")
        assert shown != first and shown.endswith("nerf / hierarchical | 2")
        new_b = b.evaluate(f"{q}.querySelector('.cmp-img-b').getAttribute('src')")
        assert new_b != src_b and new_b.endswith("nerf_hierarchical_2.png")
        assert b.evaluate(f"{q}.querySelector('.cmp-img-gt').getAttribute('src')").endswith(
            "gt_2.png"
        )
        # the new image loaded (polled for, up to 20 s, not a fixed pause: a busy machine)
        b.wait_for(f"{q}.querySelector('.cmp-img-b').naturalWidth > 0", timeout=20)
        assert b.evaluate(f"{q}.querySelector('.cmp-img-b').naturalWidth") == 24
        # the slider wipes: A's clip follows it
        b.evaluate(
            f"(() => {{ const s = {q}.querySelector('.cmp-slider'); s.value = '20';"
            " s.dispatchEvent(new Event('input')); })()"
        )
        assert b.evaluate(f"{q}.querySelector('.cmp-clip').style.width") == "20%"
        shot = b.screenshot(tmp_path / "compare.png", selector=".compare")
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert b.console_errors() == []


def test_heat_frame_deltas_and_ties_follow_the_paired_ci():
    """Δ is each mean minus its field's best; ≈ (tie) exactly where the paired bootstrap CI of
    the difference to the best contains 0: a copy of the best plus zero-mean noise ties, a
    copy 1 dB lower (noise far smaller) does not."""
    import pandas as pd

    from nvsbench.bench.report.tables import heat_frame, heat_table

    rng = np.random.default_rng(0)
    base = rng.uniform(20, 30, 12)
    noise = rng.normal(0, 0.3, 12)
    views = {
        "a": base,
        "b": base + noise - noise.mean() - 0.01,  # within noise of a
        "c": base - 1.0 + 0.01 * rng.normal(size=12),  # clearly worse
    }
    df = pd.DataFrame(
        [
            {
                "field": "f",
                "integrator": k,
                "seed": 0,
                "psnr": float(v.mean()),
                "per_view": {(0, i): float(x) for i, x in enumerate(v)},
            }
            for k, v in views.items()
        ]
    )
    h = heat_frame(df).set_index("integrator")
    assert h.loc["a", "best"] and not h.loc["b", "best"]
    assert h.loc["b", "tie"] and not h.loc["c", "tie"] and not h.loc["a", "tie"]
    assert h.loc["c", "delta"] == pytest.approx(views["c"].mean() - views["a"].mean())
    row = heat_table(heat_frame(df)).splitlines()[2]
    assert f"**{views['a'].mean():.2f}**" in row and "≈" in row.split("|")[3]
