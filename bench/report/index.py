"""``nvs-report index``: ``reports/index.md`` and ``reports/index.html``, the page that lists
every experiment, the question it answers, what it found and what it costs to reproduce.

Nothing on it is written by hand. The experiments are the configs in ``configs/experiment/``
whose report goes into the reports folder; each one's question is its report callback's
``question``; its headline verdicts (per scene: the best cell and its paired verdict against the
runner-up, the fastest) and its cost (cells, training CPU hours, torch threads) come from its
reference records (``NAME.records.json.gz``). A report without reference records is listed as
such, with the dataset digests it names, so a reader sees which results can be checked.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Sequence
from pathlib import Path

from nvsbench.bench.config.catalog import experiment_report, group_options
from nvsbench.bench.records.reference import REFERENCE_SUFFIX, Unusable, load_side
from nvsbench.bench.records.results import STATUS_OK
from nvsbench.bench.report.frame import records_frame
from nvsbench.bench.report.header import dataset_names, sample_overrides, thread_counts
from nvsbench.bench.report.tables import takeaway

INDEX_NAME = "index"
_DIGEST = re.compile(r"datasets \(scene, sha256 of its files\): (.+)$", re.M)


def experiments(reports: Path) -> list[tuple[str, dict]]:
    """``(name, report node)`` of every experiment whose report is a committed one (its
    callback writes into ``reports``; ``reports`` is where this index looks for them)."""
    out = []
    for name in group_options("experiment"):
        node = experiment_report(name)
        if node.get("name") and str(node.get("out_dir", "")).rstrip("/") == "reports":
            out.append((str(node["name"]), node))
    return out


def _cost(records: list[dict]) -> tuple[int, float, float, str]:
    """Cells, training CPU hours, wall hours of the whole cells (data, training, evaluation)
    and the torch thread counts."""
    cpu = sum(float((r.get("timing") or {}).get("cpu_s") or 0.0) for r in records)
    wall = sum(float((r.get("timing") or {}).get("total_s") or 0.0) for r in records)
    return len(records), cpu / 3600, wall / 3600, ", ".join(thread_counts(records))


def _old_digests(report: Path) -> str:
    """The dataset digests a report without records names in its provenance."""
    if not report.is_file():
        return "?"
    m = _DIGEST.search(report.read_text())
    return m.group(1).strip() if m else "?"


def entry(reports: Path, name: str, node: dict) -> dict:
    """What the index says of one experiment (from its records, or that it has none)."""
    md, page, ref = (reports / f"{name}{s}" for s in (".md", ".html", REFERENCE_SUFFIX))
    e = {"name": name, "question": node.get("question") or "", "report": md.is_file()}
    e["page"], e["records"] = page.is_file(), ref.is_file()
    if not ref.is_file():
        e["datasets"] = _old_digests(md)
        return e
    try:
        side = load_side(ref)
    except Unusable as err:
        e["records"], e["datasets"], e["error"] = False, _old_digests(md), str(err)
        return e
    df = records_frame(side.records)
    ok = df[df.status == STATUS_OK]
    e["cells"], e["cpu_h"], e["wall_h"], e["threads"] = _cost(side.records)
    e["failed"] = int((df.status != STATUS_OK).sum())
    e["datasets"] = ", ".join(dataset_names(side.records))
    e["commands"] = [c["command"] for c in side.commands]
    e["sample"] = sample_overrides(side.records)
    e["verdicts"] = [
        f"`{scene}`: {t}" for scene, g in ok.groupby("scene") if (t := takeaway(g)) is not None
    ]
    return e


def index_lines(reports: Path) -> list[str]:
    """The index page's markdown."""
    entries = [entry(reports, n, node) for n, node in experiments(reports)]
    entries = [e for e in entries if e["report"] or e["records"]]  # published ones only
    have = [e for e in entries if e["records"]]
    lines = [
        "# Reports",
        "",
        "Every experiment this harness publishes: the question it answers, what its records say "
        "and what it costs to reproduce (as recorded: the machine the records name, beside "
        "whatever else ran on it). Computed from `configs/experiment/` and each report's "
        "reference records by `nvs-report index`; nothing here is written by hand.",
        "",
        "| experiment | cells | training CPU h | wall h | torch threads | "
        "datasets (scene, digest) | files |",
        "|:--|--:|--:|--:|--:|:--|:--|",
    ]
    for e in entries:
        files = [f"[report]({e['name']}.md)"] if e["report"] else []
        files += [f"[page]({e['name']}.html)"] if e["page"] else []
        files += [f"[records]({e['name']}{REFERENCE_SUFFIX})"] if e["records"] else []
        if e["records"]:
            row = [str(e["cells"]), f"{e['cpu_h']:.2f}", f"{e['wall_h']:.2f}", e["threads"]]
            row.append(e["datasets"])
        else:
            row = ["–", "–", "–", "–", f"{e['datasets']} (no reference records)"]
        lines.append(f"| {e['name']} | " + " | ".join(row) + f" | {', '.join(files) or '–'} |")
    lines.append("")
    for e in have:
        lines += [f"## {e['name']}", ""]
        if e["question"]:
            lines += [f"**Question.** {e['question']}", ""]
        lines += [f"- {v}" for v in e["verdicts"]]
        cmd = " then ".join(f"`{c}`" for c in e.get("commands") or [])
        lines += [
            f"- Cost: {e['cells']} cells ({e['failed']} failed), {e['cpu_h']:.2f} training CPU "
            f"hours at {e['threads']} torch thread(s), {e['wall_h']:.2f} hours of wall time "
            "for the cells one after another (data, training, evaluation)."
            + (f" Made by {cmd}." if cmd else ""),
            f"- Reproduce: `nvs-report reproduce {e['name']}`"
            + (
                f"; a sample, its fastest cell: `nvs-report reproduce {e['name']} {e['sample']}`."
                if cmd and e["sample"]
                else "."
            ),
            "",
        ]
    rest = [e for e in entries if not e["records"]]
    if rest:
        lines += [
            "## Without reference records",
            "",
            "Made before reports carried their records (and before dataset generation 4, "
            "which writes the same files on every CPU); they cannot be checked by "
            "`nvs-report compare` until regenerated.",
            "",
        ]
        for e in rest:
            q = f": {e['question']}" if e["question"] else ""
            lines.append(f"- **{e['name']}**{q} Datasets named: {e['datasets']}.")
        lines.append("")
    others = other_pages(reports, {e["name"] for e in entries})
    if others:
        lines += ["## Other pages", "", *others, ""]
    return lines


def other_pages(reports: Path, experiments: set[str]) -> list[str]:
    """A line per committed markdown page that is no experiment's report: its first heading."""
    out = []
    for p in sorted(reports.glob("*.md")):
        if p.stem in experiments or p.stem == INDEX_NAME:
            continue
        head = next((ln for ln in p.read_text().splitlines() if ln.startswith("#")), p.stem)
        out.append(f"- [{p.name}]({p.name}): {head.lstrip('# ').strip()}")
    return out


def write_index(reports: Path) -> tuple[Path, Path]:
    """Write ``index.md`` and ``index.html`` into ``reports``; return their paths."""
    import pandas as pd

    from nvsbench.bench.report.html import write_html

    lines = index_lines(reports)
    md = reports / f"{INDEX_NAME}.md"
    md.write_text("\n".join(lines))
    page = write_html(
        lines,
        pd.DataFrame(),
        {},
        md.with_suffix(".html"),
        reports / f"{INDEX_NAME}_files",
        "Reports",
    )
    return md, page


def index_main(argv: Sequence[str]) -> int:
    """``nvs-report index [--reports DIR] [--check]``: 0, 1 (``--check`` and the committed
    index is not what the records give), 2 (unusable input)."""
    from nvsbench.bench.config import schema as S
    from nvsbench.bench.config.entry import ArgParser, refuse

    ap = ArgParser(
        prog="nvs-report index",
        description="Write REPORTS/index.md and index.html: every experiment, its question, "
        "its headline verdicts and its cost, from the configs and the reference records.",
    )
    ap.add_argument("--reports", type=Path, default=Path("reports"), help="default: reports")
    ap.add_argument(
        "--check",
        action="store_true",
        help="write nothing; exit 1 when REPORTS/index.md is not what the records give",
    )
    a = ap.parse_args(list(argv))
    try:
        if not a.reports.is_dir():
            raise S.ConfigError("--reports", a.reports, "not a folder (the committed reports)")
        if not a.check:
            S.writable_dir("--reports", a.reports)
    except S.ConfigError as e:
        return refuse("nvs-report index", e)
    if a.check:
        want = "\n".join(index_lines(a.reports))
        have = (
            (a.reports / f"{INDEX_NAME}.md").read_text()
            if (a.reports / "index.md").is_file()
            else ""
        )
        if want != have:
            print(
                f"[nvs-report index] {a.reports / 'index.md'} is not what the records give: "
                "run nvs-report index",
                file=sys.stderr,
            )
            return 1
        print(f"[nvs-report index] {a.reports / 'index.md'} is up to date")
        return 0
    md, page = write_index(a.reports)
    print(f"[nvs-report index] -> {md} and {page}")
    return 0
