"""``nvs-report reproduce NAME``: rerun a committed report's command into a fresh results folder
and check the rerun against the report's reference records (``reports/NAME.records.json.gz``).

The command comes from the reference records (:mod:`nvsbench.bench.records.command`): each
part's ``nvs-bench -m`` overrides, with the results and report folders set to the fresh one.
Overrides given after NAME narrow it to a sample (``field=dvgo integrator=quadrature``); a
sample checks its cells and the verdicts between them, and what it did not rerun is said, not
counted as a failure.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from nvsbench.bench.records.command import command_line, rerun_overrides
from nvsbench.bench.records.reference import REFERENCE_SUFFIX, Unusable, load_side
from nvsbench.bench.records.reproduce import EXIT_PARTIAL, OUTSIDE, check, summary

NVS_BENCH = [sys.executable, "-c", "from nvsbench.bench.cell.run import main; main()"]


def available(reports: Path) -> list[str]:
    """The reports in ``reports`` that have reference records."""
    return sorted(
        p.name.removesuffix(REFERENCE_SUFFIX) for p in reports.glob(f"*{REFERENCE_SUFFIX}")
    )


def sample_status(c, sample: bool) -> int:
    """The exit status of a check: :attr:`Check.exit_status`, except that a sample (overrides
    given) is not partial for what it left out, and fails on a cell outside the noise."""
    if not sample or c.exit_status != EXIT_PARTIAL:
        return c.exit_status
    return 1 if any(x.status == OUTSIDE for x in c.cells) or c.failed else 0


def reproduce_main(argv: Sequence[str]) -> int:
    """0: reproduced (every verdict rechecked holds; for a sample: its cells within noise),
    1: a verdict changed, a cell failed (or, in a sample, fell outside the noise),
    3: part of the reference not rerun, 2: unusable input."""
    from nvsbench.bench.config import schema as S
    from nvsbench.bench.config.entry import ArgParser, fail, refuse

    ap = ArgParser(
        prog="nvs-report reproduce",
        description="Rerun a committed report's command into a fresh results folder and check "
        "it against the report's reference records (nvs-report compare). Exit 0: reproduced; "
        "1: a verdict or a sampled cell did not; 3: part of the reference not rerun; "
        "2: unusable input.",
    )
    ap.add_argument("name", help="a report with reference records, e.g. quick (reports/NAME.md)")
    ap.add_argument(
        "overrides",
        nargs="*",
        help="nvs-bench overrides that narrow the rerun to a sample, e.g. field=dvgo",
    )
    ap.add_argument("--reports", type=Path, default=Path("reports"), help="default: reports")
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="the fresh folder (default results/reproduce/NAME-TIME); must not hold records",
    )
    ap.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    a = ap.parse_args(list(argv))
    ref_path = a.reports / f"{a.name}{REFERENCE_SUFFIX}"
    out = a.out or Path("results") / "reproduce" / f"{a.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        if not ref_path.is_file():
            have = ", ".join(available(a.reports)) or "none"
            raise S.ConfigError(
                "NAME", a.name, f"no {ref_path}; reports with reference records: {have}"
            )
        bad = [o for o in a.overrides if "=" not in o or o.startswith("-")]
        if bad:
            raise S.ConfigError("OVERRIDES", bad[0], "give nvs-bench overrides KEY=VALUE")
        if out.exists() and any(out.rglob("result.json")):
            raise S.ConfigError("--out", out, "holds records already: name a fresh folder")
        S.writable_dir("--out", out)
    except S.ConfigError as e:
        return refuse("nvs-report reproduce", e)
    try:
        ref = load_side(ref_path)
    except Unusable as e:
        fail("nvs-report reproduce", f"error: {e}")
    if not ref.commands:
        fail(
            "nvs-report reproduce",
            f"error: {ref_path} names no command (exported before commands were kept): rerun "
            f"its sweep and compare by hand (nvs-report compare {ref_path} RESULTS)",
        )
    results = out / "results"
    runs = [rerun_overrides(c, results, out, list(a.overrides)) for c in ref.commands]
    for ov in runs:
        print(f"[nvs-report reproduce] {command_line(ov)}", flush=True)
    if a.dry_run:
        return 0
    bench_rc = 0
    for ov in runs:
        bench_rc = max(bench_rc, subprocess.run([*NVS_BENCH, "-m", *ov]).returncode)
    if not results.is_dir():
        fail("nvs-report reproduce", f"error: nvs-bench exited {bench_rc} and wrote no results")
    try:
        c = check(ref, load_side(results))
    except Unusable as e:
        fail("nvs-report reproduce", f"error: {e}")
    (out / "compare.md").write_text("\n".join(c.full))
    print("\n".join(c.lines))
    status = sample_status(c, bool(a.overrides))
    if a.overrides and status == 0 and c.exit_status == EXIT_PARTIAL:
        n_hold = len(c.rechecked)
        print(
            f"[nvs-report reproduce] a sample ({' '.join(a.overrides)}): {len(c.cells)} of "
            f"{len(ref.records)} reference cells rerun, each within noise; {n_hold} of "
            f"{len(c.verdicts)} verdicts had both sides rerun, all hold; the full check: "
            f"{out / 'compare.md'}",
            flush=True,
        )
    else:
        print(summary(c), file=sys.stderr if status else sys.stdout, flush=True)
    return status or (1 if bench_rc else 0)
