"""The report's sections beside the per-scene ones (:mod:`nvsbench.bench.report.writer`): the
failed cells, the seed study, one trained model rendered by several integrators, included
sections (nvs-perf's table) with the report's pairs they leave out, the papers' numbers, the
invalid records."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from nvsbench.bench.records.results import STATUS_OK
from nvsbench.bench.report.tables import md, papers_table, seed_claims, seed_table


def failed_lines(df: pd.DataFrame) -> list[str]:
    """The failed cells and their errors."""
    failed = df[df.status != STATUS_OK]
    if failed.empty:
        return []
    return ["## Failed cells", "", md(failed[["scene", "field", "integrator", "error"]]), ""]


def seed_study_lines(df: pd.DataFrame) -> list[str]:
    """The seed study's models beside its published PSNR, and which of its orderings hold."""
    st = seed_table(df)
    if not st:
        return []
    lines = [
        "## The seed's linear + square study",
        "",
        "The seed's published numbers come from its own scenes and protocol; "
        "our scenes (generated Lego-like meshes, white background) differ, "
        "so compare orderings, not values.",
        "",
        st,
        "",
    ]
    claims = seed_claims(df)
    if claims:
        lines += [
            "Which of the seed's orderings hold here: each claim A > B tested on our "
            "records with the paired 95% CI above (holds / reversed: the CI excludes 0 "
            "on the claimed / the opposite side). Each cell ran its field's own step "
            "budget; the 'PSNR at T s' tables above compare the same cells at equal "
            "training seconds.",
            "",
            claims,
            "",
        ]
    return lines


ALSO_FORMATS = {"PSNR": ".2f", "SSIM": ".4f", "ΔPSNR vs own": "+.2f", "render ms/img": ".0f"}


def also_rendered_lines(records: list[dict]) -> list[str]:
    """One trained model, several renderers: each record's own test metrics beside those of
    the integrators its ``eval.also_with`` named (the record's ``also_rendered``)."""
    rows = []
    for r in records:
        if r.get("status") != STATUS_OK or not r.get("also_rendered"):
            continue
        own = {
            "integrator": r["integrator"],
            "psnr": r["metrics"]["psnr"],
            "ssim": r["metrics"]["ssim"],
            "render_s_per_image": r["timing"]["render_s_per_image"],
        }
        for a in [own, *r["also_rendered"]]:
            row = {
                "scene": r["scene"],
                "field": r["field"],
                "trained with": r["integrator"],
                "seed": r["seed"],
                "rendered by": a["integrator"],
            }
            if "skipped" in a:
                row.update({"PSNR": None, "SSIM": None, "render ms/img": None})
                row["note"] = a["skipped"]
            else:
                row["PSNR"], row["SSIM"] = a["psnr"], a["ssim"]
                row["ΔPSNR vs own"] = a["psnr"] - own["psnr"]
                row["render ms/img"] = 1000 * a["render_s_per_image"]
            rows.append(row)
    if not rows:
        return []
    table = pd.DataFrame(rows).sort_values(
        ["scene", "field", "trained with", "seed"], kind="stable"
    )
    return [
        "## One trained model, several renderers",
        "",
        "Each model rendered on the same test views by the integrator it trained with (first "
        "row) and by the others its cell's eval.also_with named; ΔPSNR against the first row.",
        "",
        md(table, floatfmt=tuple(ALSO_FORMATS.get(c, "") for c in table.columns)),
        "",
    ]


def table_pairs(text: str) -> set[tuple[str, str]] | None:
    """The (field, integrator) rows of the first markdown table in ``text`` whose first two
    columns are ``field`` and ``integrator``; None when it has no such table."""
    rows = [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in text.splitlines()
        if line.strip().startswith("|")
    ]
    if not rows or rows[0][:2] != ["field", "integrator"]:
        return None
    return {(r[0], r[1]) for r in rows[2:] if len(r) >= 2}


def uncovered_note(text: str, df: pd.DataFrame | None) -> list[str]:
    """The report's field × integrator pairs that a section's table leaves out, in one line."""
    covered = table_pairs(text)
    if covered is None or df is None or df.empty:
        return []
    missing = sorted(set(zip(df.field, df.integrator, strict=True)) - covered)
    if not missing:
        return []
    return [
        f"Not in this table: {', '.join(f'{f} × {i}' for f, i in missing)} (cells of this "
        "report: nvs-perf times ray-batch training steps, so an integrator that draws whole "
        "images is left out; a pair newer than the table needs `nvs-perf -o reports "
        "--overwrite`).",
        "",
    ]


def extra_lines(extra_sections: list[Path] | None, df: pd.DataFrame | None = None) -> list[str]:
    """Each given markdown file that exists, verbatim (e.g. the nvs-perf section), and the
    report's field × integrator pairs its table leaves out."""
    lines = []
    for sec in extra_sections or []:
        if Path(sec).exists():
            text = Path(sec).read_text().strip()
            lines += [text, "", *uncovered_note(text, df)]
    return lines


def papers_lines(df: pd.DataFrame | None = None) -> list[str]:
    """The papers' own NeRF-synthetic means of the report's fields, for context."""
    table = papers_table(None if df is None or df.empty else set(df.field))
    if table is None:
        return []
    return [
        "## Published numbers for context",
        "",
        "Mean test PSNR / SSIM on NeRF-synthetic (800×800, 8 scenes, paper-scale GPU "
        "training) as each paper reports them; our scenes, resolution and budgets differ.",
        "",
        table,
        "",
    ]


def invalid_lines(problems: list[str]) -> list[str]:
    """The records that could not be read."""
    if not problems:
        return []
    return ["## Invalid records (ignored)", ""] + [f"- {p}" for p in problems] + [""]
