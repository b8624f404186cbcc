"""``nvs-report RESULTS_DIR -o reports/NAME.md``: result records -> markdown tables and figures.

Reads records only (never trains). Writes ``NAME.md`` and its figures in ``NAME_files/``
(without ``-o``: ``RESULTS_DIR/<its name>.md``, beside the records it reads; a file tracked by
git is written over only with ``--overwrite``):
per-scene field × integrator tables (PSNR, SSIM, train s, render ms per image, colour and
density evaluations per ray, status), a PSNR-vs-train-time scatter, a PSNR-vs-colour-samples
plot, an image grid (ground truth and every cell on the same test views), the seed-table
comparison, and the papers' published numbers for context. ``--strict`` exits non-zero when a
cell failed, a record is invalid, or fewer cells than ``--expect-cells`` are present.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pandas as pd

from nvsbench.bench.records.command import read_commands
from nvsbench.bench.records.console import SUBCOMMANDS
from nvsbench.bench.records.results import STATUS_OK, find_records
from nvsbench.bench.records.sweep import keep_command
from nvsbench.bench.report.cost import cost_section
from nvsbench.bench.report.figures import (
    ERROR_MAP_MAX,
    GRID_VIEWS,
    image_grid,
    plot_curves,
    plot_heatmap,
    plot_psnr_vs_samples,
    plot_psnr_vs_time,
)
from nvsbench.bench.report.frame import budget_swept, load_frame
from nvsbench.bench.report.geometry import geometry_section
from nvsbench.bench.report.header import header_lines
from nvsbench.bench.report.overwrite import check_overwrite, tracked_paths
from nvsbench.bench.report.sections import (
    also_rendered_lines,
    extra_lines,
    failed_lines,
    invalid_lines,
    papers_lines,
    seed_study_lines,
)
from nvsbench.bench.report.tables import (
    at_time_table,
    fold,
    heat_frame,
    heat_table,
    late_gain_table,
    n_color_table,
    one_seed_note,
    paired_comparisons_by_budget,
    scene_table,
    seed_mean_table,
)
from nvsbench.bench.stats import published
from nvsbench.bench.stats import verdicts as V


def _rel(path: Path, start: Path) -> str:
    return os.path.relpath(path, start).replace(os.sep, "/")


CELL_TABLE_OPEN_MAX = 12  # longer cell tables fold into a <details> block


def heat_applies(ok: pd.DataFrame) -> bool:
    """A heat map needs a field with several integrators and one colour budget per
    configuration."""
    return (
        not ok.empty
        and int(ok.groupby("field").integrator.nunique().max()) > 1
        and not budget_swept(ok)
    )


def _heat_lines(scene, heat: pd.DataFrame, fig_dir: Path, md_dir: Path, ok=None) -> list[str]:
    """The field × integrator heat map: its markdown table and its figure (or, where every
    field ran one integrator, the line that says why there is none)."""
    if heat.empty:
        if ok is not None and not ok.empty and ok.field.nunique() > 1 and not heat_applies(ok):
            if not budget_swept(ok):
                return [
                    "No field × integrator heat map: each field ran one integrator, so no "
                    "field has an integrator to compare with (the cells are in the table).",
                    "",
                ]
        return []
    p = fig_dir / f"{str(scene).replace('/', '_')}_heatmap.png"
    plot_heatmap(heat, p)
    return [
        "PSNR, field × integrator: the mean over seeds and, in brackets, Δ to the field's best "
        "(bold); ≈: within noise of the best, the paired 95% CI of the difference contains 0.",
        "",
        heat_table(heat),
        "",
        f"![heat map: Δ PSNR to each field's best]({_rel(p, md_dir)})",
        "",
    ]


def _cell_table_lines(g: pd.DataFrame) -> list[str]:
    """Every cell of the scene; folded (GitHub renders <details>) when it is long."""
    table = scene_table(g)
    if len(g) <= CELL_TABLE_OPEN_MAX:
        return [table, ""]
    return [
        f"<details><summary>All {len(g)} cells: PSNR, SSIM, times, evaluations, status</summary>",
        "",
        table,
        "",
        "</details>",
        "",
    ]


def _scene_table_lines(
    ok: pd.DataFrame, at_times: list[float] | None, pairs: bool = True
) -> list[str]:
    """One scene's tables beyond the cell table and the heat map: seed note and means, the
    n_color sweep, PSNR at training times and the late-gain table (``pairs``: the scene has
    paired comparisons, which the seed note points to)."""
    lines = []
    note = one_seed_note(ok, pairs)
    if note:
        lines += [note, ""]
    means = seed_mean_table(ok) if not ok.empty else None
    if means:
        lines += ["Mean over seeds (std: sample standard deviation):", "", means, ""]
    if not ok.empty and budget_swept(ok):
        lines += [
            "PSNR by colour evaluations per ray (n_color):",
            "",
            n_color_table(ok),
            "",
            "Training seconds by n_color:",
            "",
            n_color_table(ok, "train_s", ".1f"),
            "",
        ]
    if at_times and not ok.empty:
        gains = late_gain_table(ok) is not None
        lines += [
            "PSNR at training time T, from each cell's anytime curve (the last "
            "checkpoint at or before T; held-out pixels, see curve_set in the records)"
            + (
                "; still improving when the budget ended? steps, and the PSNR the curve's "
                "held-out pixels gained from the last checkpoint in the first half of the "
                "steps to the last step"
                if gains
                else ""
            )
            + ":",
            "",
            *fold(at_time_table(ok, at_times, gains), "PSNR at each T, every configuration"),
        ]
    return lines


def _scene_figure_lines(scene, g: pd.DataFrame, ok: pd.DataFrame, fig_dir: Path, md_dir: Path):
    """One scene's figures (written into ``fig_dir``) and their markdown links."""
    if ok.empty:
        return []
    tag = str(scene).replace("/", "_")
    p1, p2 = fig_dir / f"{tag}_psnr_vs_time.png", fig_dir / f"{tag}_psnr_vs_samples.png"
    lines = []
    p4 = fig_dir / f"{tag}_curves.png"
    if plot_curves(ok, p4):
        lines += [
            "Anytime curves, a panel per field (colour: integrator):",
            "",
            f"![PSNR vs training seconds]({_rel(p4, md_dir)})",
            "",
        ]
    plot_psnr_vs_time(ok, p1)
    plot_psnr_vs_samples(ok, p2)
    lines += [
        "Test PSNR against cost, a panel per field (colour: integrator):",
        "",
        f"![PSNR vs train time]({_rel(p1, md_dir)})",
        f"![PSNR vs colour samples]({_rel(p2, md_dir)})",
        "",
    ]
    p3 = fig_dir / f"{tag}_grid.png"
    if image_grid(g, p3):
        lines += [
            "Test views, a panel per field (lowest seed) on its hardest of the first "
            f"{GRID_VIEWS} test views: ground truth, "
            "then each integrator's render with the region where the field errs most outlined, "
            f"that region zoomed, and the error map |render − gt| (magma, black 0 to bright "
            f"{ERROR_MAP_MAX}).",
            "",
            f"![image grid]({_rel(p3, md_dir)})",
            "",
        ]
    return lines


def scene_heat(ok: pd.DataFrame) -> pd.DataFrame:
    """The scene's heat-map cells (:func:`heat_frame`; empty where no heat map applies)."""
    return heat_frame(ok) if heat_applies(ok) else heat_frame(ok.iloc[:0])


def _scene_lines(
    df: pd.DataFrame, at_times, fig_dir: Path, md_dir: Path, heats: dict | None = None
) -> list[str]:
    """A section per scene (heat map, cell table, tables, figures), then every scene's paired
    comparisons in one section. Each scene's heat-map frame goes into ``heats``."""
    lines, comparisons = [], []
    for scene, g in df.groupby("scene"):
        ok = g[g.status == STATUS_OK]
        heat = scene_heat(ok)
        if heats is not None:
            heats[scene] = heat
        lines += [f"## Scene `{scene}`", ""]
        lines += _heat_lines(scene, heat, fig_dir, md_dir, ok)
        lines += _cell_table_lines(g)
        pc = paired_comparisons_by_budget(ok) if not ok.empty else None
        lines += _scene_table_lines(ok, at_times, pairs=bool(pc))
        if pc:
            comparisons += [f"Scene `{scene}`:", "", *fold(pc, f"Every pair of `{scene}`")]
        lines += _scene_figure_lines(scene, g, ok, fig_dir, md_dir)
    if comparisons:
        lines += [
            "## Paired comparisons (95% CI)",
            "",
            "ΔPSNR = A − B, the mean over test views × seeds, paired by view and seed; "
            f"95% bootstrap CI (scipy.stats.bootstrap, BCa, {V.N_RESAMPLES} resamples). "
            "better / worse: the CI excludes 0.",
            "",
            *comparisons,
        ]
    return lines


def write_report(
    results_dir: Path,
    out: Path,
    title: str | None = None,
    extra_sections: list[Path] | None = None,
    at_times: list[float] | None = None,
    html: bool = False,
    question: str | None = None,
) -> tuple[Path, pd.DataFrame, list[str]]:
    """Write the report of ``results_dir``'s records to ``out`` (figures in ``<stem>_files/``);
    return ``(out, the records' frame, the invalid records)``. The markdown is a sequence of
    sections, each a function returning its lines: a new section is one more ``lines +=``.
    With ``html``, the same lines and frame also make ``<stem>.html`` (bench/report/html.py)."""
    results_dir, out = Path(results_dir), Path(out)
    df, records, problems = load_frame(results_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig_dir = out.parent / f"{out.stem}_files"
    fig_dir.mkdir(exist_ok=True)
    commands = read_commands(results_dir)
    if question is None:  # the experiment's own, where the records came from one
        from nvsbench.bench.config.catalog import experiment_report

        question = next(
            (q for c in commands if (q := experiment_report(c.get("experiment")).get("question"))),
            None,
        )
    lines = header_lines(df, records, title or out.stem, commands, question)
    heats: dict = {}
    if not df.empty:
        lines += _scene_lines(df, at_times, fig_dir, out.parent, heats)
        lines += failed_lines(df)
        lines += seed_study_lines(df)
    lines += also_rendered_lines(records)
    lines += geometry_section(records, fig_dir, out.parent)  # bench/report/geometry.py
    lines += extra_lines(extra_sections, df)
    lines += cost_section(records)  # bench/report/cost.py: cost in reference units, speed-ups
    lines += published.published_section(df, records)  # per-scene papers' numbers, Kendall tau
    lines += papers_lines(df)
    lines += invalid_lines(problems)
    out.write_text("\n".join(lines))
    if html:
        from nvsbench.bench.report.html import write_html

        write_html(lines, df, heats, out.with_suffix(".html"), fig_dir, title or out.stem)
    return out, df, problems


def report_paths(out: Path, html: bool = False) -> list[Path]:
    """What writing the report ``out`` replaces: the markdown, its figures' folder, the page."""
    out = Path(out)
    return [out, out.parent / f"{out.stem}_files"] + ([out.with_suffix(".html")] if html else [])


class ReportCallback:
    """Hydra callback: write the report when a multirun ends and print its path. A report in
    ``out_dir`` that git tracks is written over only with ``overwrite``; else the report goes
    into the results folder and the line printed says how to publish it."""

    def __init__(
        self,
        name: str,
        out_dir: str = "reports",
        extra_sections=None,
        at_times=None,
        html: bool = False,
        overwrite: bool = False,
        question: str | None = None,
    ):
        self.name, self.out_dir, self.html = name, out_dir, bool(html)
        self.question = question
        self.overwrite = bool(overwrite)
        self.extra_sections = list(extra_sections or [])
        self.at_times = [float(t) for t in at_times] if at_times else None

    def on_multirun_end(self, config, **kwargs) -> None:
        records, _ = find_records(Path(config.results_dir))
        if not records:  # every cell failed before writing a record, or none ran
            print(
                f"[nvs-report] no result records in {config.results_dir}: no report written",
                file=sys.stderr,
            )
            return
        keep_command(config)  # before the report, whose header names it
        out = Path(self.out_dir) / f"{self.name}.md"
        kept = None if self.overwrite else next(iter(tracked_paths(report_paths(out))), None)
        if kept is not None:
            out = Path(config.results_dir) / f"{self.name}.md"
        path, df, _ = write_report(
            Path(config.results_dir),
            out,
            title=self.name,
            extra_sections=[Path(p) for p in self.extra_sections],
            at_times=self.at_times,
            html=self.html,
            question=self.question,
        )
        n_failed = int((df.status != STATUS_OK).sum()) if not df.empty else 0
        print(f"[nvs-report] {len(df)} cells, {n_failed} failed -> report: {path}")
        if kept is not None:
            print(
                f"[nvs-report] {kept} is tracked by git and was left as it is; to replace it: "
                f"nvs-report {config.results_dir} -o {Path(self.out_dir) / (self.name + '.md')} "
                "--overwrite (or rerun with hydra.callbacks.report.overwrite=true)"
            )

    # Hydra calls these too; nothing to do.
    def on_run_start(self, config, **kwargs): ...
    def on_run_end(self, config, **kwargs): ...
    def on_multirun_start(self, config, **kwargs): ...
    def on_job_start(self, config, **kwargs): ...
    def on_job_end(self, config, job_return, **kwargs): ...


def main(argv=None) -> int:
    """``nvs-report``: 0, 1 (``--strict`` and a failed, invalid or missing cell) or 2 (a misused
    argument, refused in one line before anything is read or written). ``nvs-report compare``
    and ``nvs-report export``: :mod:`nvsbench.bench.records.reproduce`."""
    from nvsbench.bench.config import schema as S
    from nvsbench.bench.config.entry import ArgParser, refuse

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in SUBCOMMANDS:  # nvs-report compare REF RESULTS | export RESULTS OUT
        return SUBCOMMANDS[argv[0]](argv[1:])
    ap = ArgParser(prog="nvs-report", description=__doc__.splitlines()[0])
    ap.add_argument(
        "results_dir", type=Path, help="folder with result records (searched recursively)"
    )
    ap.add_argument(
        "-o",
        "--out",
        type=Path,
        default=None,
        help="report path (default RESULTS_DIR/<its name>.md, beside the records)",
    )
    ap.add_argument(
        "--overwrite",
        action="store_true",
        help="write over a report (or its figures or page) that git tracks; refused without it",
    )
    ap.add_argument(
        "--title", default=None, help="the report's name in its title (default: OUT's stem)"
    )
    ap.add_argument(
        "--section",
        action="append",
        type=Path,
        default=[],
        help="a markdown file to include (e.g. the nvs-perf section); repeatable",
    )
    ap.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 if any cell failed, a record is invalid, or cells are missing",
    )
    ap.add_argument(
        "--expect-cells",
        type=int,
        default=None,
        help="with --strict: the number of cells the sweep should have produced",
    )
    ap.add_argument(
        "--at-time",
        default=None,
        help="comma-separated training seconds, e.g. 10,30,100: a 'PSNR at T s' table per scene",
    )
    ap.add_argument(
        "--html",
        action="store_true",
        help="also write <out stem>.html: the same report as one page with sortable tables, "
        "interactive curves and an image comparison (opens from disk, no network)",
    )
    ap.add_argument(
        "--experiment",
        default=None,
        help="take the title, --at-time, --section and --html of configs/experiment/NAME.yaml's "
        "report, as its sweep writes it (e.g. to re-render a committed report)",
    )
    a = ap.parse_args(argv)
    out = a.out or a.results_dir / f"{a.results_dir.resolve().name}.md"
    question = None
    try:
        if a.experiment is not None:
            from nvsbench.bench.config.catalog import experiment_report, group_options

            node = experiment_report(a.experiment)
            if not node:
                raise S.ConfigError(
                    "--experiment",
                    a.experiment,
                    "no such experiment with a report; one of "
                    + ", ".join(n for n in group_options("experiment") if experiment_report(n)),
                )
            a.title = a.title or node.get("name")
            if a.at_time is None and node.get("at_times"):
                a.at_time = ",".join(str(t) for t in node["at_times"])
            a.section = a.section or [Path(p) for p in node.get("extra_sections") or []]
            a.html = a.html or bool(node.get("html"))
            question = node.get("question")
        try:
            at_times = [float(t) for t in a.at_time.split(",")] if a.at_time else None
        except ValueError:
            at_times = []
        if at_times is not None and not (at_times and all(t > 0 for t in at_times)):
            raise S.ConfigError("--at-time", a.at_time, "give positive seconds like 10,30,100")
        if not a.results_dir.is_dir():
            raise S.ConfigError("results_dir", a.results_dir, "not a folder of results")
        S.integer(0, null=True).check("--expect-cells", a.expect_cells)
        for sec in a.section:
            if not sec.is_file():
                raise S.ConfigError("--section", sec, "no such file (a markdown section)")
        S.writable_file("--out", out)
        check_overwrite("--out", report_paths(out, a.html), a.overwrite)
        if not any(find_records(a.results_dir)):
            raise S.ConfigError(
                "results_dir", a.results_dir, "no result records in it (a sweep writes them)"
            )
    except S.ConfigError as e:
        return refuse("nvs-report", e)
    path, df, problems = write_report(
        a.results_dir, out, a.title, a.section, at_times, html=a.html, question=question
    )
    n_failed = int((df.status != STATUS_OK).sum()) if not df.empty else 0
    print(
        f"[nvs-report] {len(df)} cells, {n_failed} failed -> report: {path}"
        + (f" and {path.with_suffix('.html')}" if a.html else "")
    )
    if a.strict:
        bad = []
        if n_failed:
            bad.append(
                f"{n_failed} failed cell(s): "
                + "; ".join(
                    f"{r.field}/{r.integrator}: {r.error}"
                    for r in df[df.status != STATUS_OK].itertuples()
                )
            )
        if problems:
            bad.append(f"{len(problems)} invalid record(s)")
        if a.expect_cells is not None and len(df) < a.expect_cells:
            bad.append(f"{len(df)} cells present, {a.expect_cells} expected")
        if bad:
            print("nvs-report --strict: " + " | ".join(bad), file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
