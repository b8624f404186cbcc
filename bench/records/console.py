"""The command lines ``nvs-report compare`` (:func:`compare_main`) and ``nvs-report export``
(:func:`export_main`): arguments checked in one line, then :mod:`nvsbench.bench.records.reproduce`
and :mod:`nvsbench.bench.records.reference` do the work."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from nvsbench.bench.records.command import read_commands
from nvsbench.bench.records.reference import Unusable, load_side, write_reference
from nvsbench.bench.records.reproduce import (
    EXIT_PARTIAL,
    TOLERANCE_PSNR_DB,
    TOLERANCE_SSIM,
    check,
    summary,
)
from nvsbench.bench.records.results import find_records


def compare_main(argv: Sequence[str]) -> int:
    """``nvs-report compare REFERENCE RESULTS [-o FILE] [--full] [--tolerance DB]``: 0 (every
    verdict rechecked and holds), 1 (a verdict changed), 3 (part of the reference not rerun, the
    rest holds), 2 (unusable input)."""
    from nvsbench.bench.config import schema as S
    from nvsbench.bench.config.entry import ArgParser, fail, refuse

    ap = ArgParser(
        prog="nvs-report compare",
        description="Did RESULTS reproduce REFERENCE? Per-cell differences against the "
        "reference's noise, and whether each of its paired-comparison verdicts holds. "
        "Exit 0: every verdict rechecked and holds; 1: a verdict changed; "
        f"{EXIT_PARTIAL}: the rechecked hold but part of the reference was not rerun; "
        "2: unusable input.",
    )
    ap.add_argument("reference", type=Path, help="a .records.json.gz beside a report, or results")
    ap.add_argument("results", type=Path, help="a results folder (or another reference file)")
    ap.add_argument(
        "-o", "--out", type=Path, default=None, help="write the full check (every row) here (.md)"
    )
    ap.add_argument(
        "--full", action="store_true", help="print every cell's and every verdict's row"
    )
    ap.add_argument(
        "--tolerance",
        default=None,
        help=f"PSNR dB[,SSIM] noise of one-seed cells (default {TOLERANCE_PSNR_DB:g},"
        f"{TOLERANCE_SSIM:g})",
    )
    a = ap.parse_args(list(argv))
    try:
        tol = None
        if a.tolerance is not None:
            try:
                parts = [float(x) for x in a.tolerance.split(",")]
            except ValueError:
                parts = []
            if not (1 <= len(parts) <= 2 and all(p >= 0 for p in parts)):
                raise S.ConfigError("--tolerance", a.tolerance, "give DB or DB,SSIM, e.g. 0.5,0.01")
            tol = (parts[0], parts[1] if len(parts) == 2 else TOLERANCE_SSIM)
        if a.out is not None:
            S.writable_file("--out", a.out)
    except S.ConfigError as e:
        return refuse("nvs-report compare", e)
    try:
        ref, new = load_side(a.reference), load_side(a.results)
        c = check(ref, new, tol)
    except Unusable as e:
        fail("nvs-report compare", f"error: {e}")
    print("\n".join(c.full if a.full else c.lines))
    if a.out is not None:
        a.out.write_text("\n".join(c.full))
    out = sys.stderr if c.exit_status else sys.stdout
    print(summary(c), file=out, flush=True)
    return c.exit_status


def export_main(argv: Sequence[str]) -> int:
    """``nvs-report export RESULTS OUT``: the reference records of a results folder."""
    from nvsbench.bench.config import schema as S
    from nvsbench.bench.config.entry import ArgParser, fail, refuse

    ap = ArgParser(
        prog="nvs-report export",
        description="Write the compact reference records of RESULTS (reports/NAME.records.json.gz)",
    )
    ap.add_argument("results", type=Path, help="folder with result records (searched recursively)")
    ap.add_argument("out", type=Path, help="e.g. reports/quick.records.json.gz (.json: no gzip)")
    ap.add_argument("--overwrite", action="store_true", help="write over an OUT that git tracks")
    a = ap.parse_args(list(argv))
    try:
        if not a.results.is_dir():
            raise S.ConfigError("RESULTS", a.results, "not a folder of results")
        if not (a.out.name.endswith(".json.gz") or a.out.suffix == ".json"):
            raise S.ConfigError("OUT", a.out, "name it NAME.records.json.gz (or .json)")
        S.writable_file("OUT", a.out)
        from nvsbench.bench.report.overwrite import check_overwrite

        check_overwrite("OUT", [a.out], a.overwrite)
    except S.ConfigError as e:
        return refuse("nvs-report export", e)
    records, problems = find_records(a.results)
    if not records:
        fail("nvs-report export", f"error: {a.results}: no valid result record in it")
    name = a.out.name.removesuffix(".json").removesuffix(".json.gz").removesuffix(".records")
    write_reference(records, a.out, report=f"{name}.md", commands=read_commands(a.results))
    size = a.out.stat().st_size
    print(
        f"[nvs-report export] {len(records)} records ({len(problems)} invalid skipped) -> "
        f"{a.out} ({size / 1024:.0f} KiB)"
    )
    return 0


def reproduce_main(argv: Sequence[str]) -> int:
    """``nvs-report reproduce NAME [OVERRIDES]``: :mod:`nvsbench.bench.records.rerun`."""
    from nvsbench.bench.records.rerun import reproduce_main as run

    return run(argv)


def index_main(argv: Sequence[str]) -> int:
    """``nvs-report index``: :mod:`nvsbench.bench.report.index`."""
    from nvsbench.bench.report.index import index_main as run

    return run(argv)


SUBCOMMANDS = {
    "compare": compare_main,
    "export": export_main,
    "reproduce": reproduce_main,
    "index": index_main,
}
