"""Did a rerun reproduce a reference? The check of one run against another.

The reference records a committed report travels with are written and read by
:mod:`nvsbench.bench.records.reference` (``nvs-report export``); the command lines are in
:mod:`nvsbench.bench.records.console`, the matching of cells and the rechecked verdicts in
:mod:`nvsbench.bench.records.rechecks`.

``nvs-report compare REFERENCE RESULTS`` matches the cells of two sides (each a reference file
or a results folder) by configuration, the identity config less the keys that name the machine,
so a cell at another device, thread count or CPU kernel width is the same cell. Per cell it
prints ΔPSNR / ΔSSIM and whether the difference is inside what the reference shows as noise:
twice the seed-to-seed standard deviation of that configuration where the reference ran several
seeds, else the stated tolerance (:data:`TOLERANCE_PSNR_DB`, :data:`TOLERANCE_SSIM`). Then it
recomputes every paired comparison of the reference on both sides and says whether each verdict
holds. It prints one screen (the counts, what ran differently, the cells outside noise and the
verdicts that changed); ``--full`` prints the per-cell and per-verdict tables, ``-o FILE``
writes them. Exit 0 when every verdict was rechecked and holds, 1 when one changed, 3 when all
rechecked hold but part of the reference was not rerun (its cells, or verdicts with a side
missing), 2 on unusable input (no such file, not records, nothing in common).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dataclass_field

import numpy as np
import pandas as pd

from nvsbench.bench.records.rechecks import (
    CHANGED,
    GEOMETRY_VERDICTS,
    HOLDS,
    NOT_RERUN,
    REVERSED,
    VerdictCheck,
    by_key,
    configuration_key,
    label,
    verdict_checks,
)
from nvsbench.bench.records.reference import (  # noqa: F401  (re-exported for callers)
    REFERENCE_FORMAT,
    Side,
    Unusable,
    load_side,
    reference_path,
    write_reference,
)
from nvsbench.bench.records.results import STATUS_OK
from nvsbench.bench.stats import verdicts as V

# A configuration's noise where the reference ran one seed of it. The quick budget turns a
# rounding-level change (another CPU kernel width, a regenerated dataset whose edge pixels moved)
# into up to 0.41 dB (mean 0.04-0.07) on one seed (docs/design.md §12): a difference inside this
# is such a change, not a broken install.
TOLERANCE_PSNR_DB = 0.5
TOLERANCE_SSIM = 0.01
# With several seeds: inside noise when |Δ| <= SEED_SPREAD_K x the seeds' standard deviation.
SEED_SPREAD_K = 2.0
# Differing dataset files named per scene (the rest counted).
MAX_FILES_NAMED = 8
PROVENANCE_KEYS = (
    ("machine", "device"),
    ("machine", "cpu_capability"),
    ("machine", "cpu_kernels"),
    ("machine", "torch_threads"),
    ("machine", "omp_wait_policy"),
    ("versions", "torch"),
    ("versions", "numpy"),
    ("git", "commit"),
)
# Per cell, what of how it ran differs between the sides (the numbers move with each).
RUN_KEYS = {
    "threads": ("machine", "torch_threads"),
    "kernels": ("machine", "cpu_capability"),
    "data": ("dataset", "files_sha256"),
}
EXACT, INSIDE, OUTSIDE = "exact", "inside noise", "OUTSIDE noise"
# The exit status when every rechecked verdict holds but part of the reference was not rerun.
EXIT_PARTIAL = 3
# Cells outside noise, failed cells and changed verdicts named on the one-screen summary.
MAX_NAMED = 8


# --- Per cell ---


@dataclass
class CellDiff:
    scene: str
    field: str
    integrator: str
    budget: str
    seed: int
    ref_psnr: float
    psnr: float
    d_psnr: float
    d_ssim: float
    noise_psnr: float
    noise_ssim: float
    noise_from: str  # "2σ of N seeds" or "tolerance"
    status: str  # EXACT | INSIDE | OUTSIDE
    ran_at: str  # the run keys that differ from the reference's, "" when none


def _metric(rec: dict, name: str) -> float:
    v = (rec.get("metrics") or {}).get(name)
    return float("nan") if v is None else float(v)


def noise_of(ref_records: list[dict]) -> dict[str, tuple[float, float, str]]:
    """Per configuration key: (PSNR noise, SSIM noise, where it comes from) from the reference."""
    groups: dict[str, list[dict]] = {}
    for r in ref_records:
        if r["status"] == STATUS_OK:
            groups.setdefault(configuration_key(r), []).append(r)
    out = {}
    for k, g in groups.items():
        if len(g) >= 2:
            p = np.std([_metric(r, "psnr") for r in g], ddof=1)
            s = np.std([_metric(r, "ssim") for r in g], ddof=1)
            out[k] = (SEED_SPREAD_K * p, SEED_SPREAD_K * s, f"{SEED_SPREAD_K:g}σ of {len(g)} seeds")
        else:
            out[k] = (TOLERANCE_PSNR_DB, TOLERANCE_SSIM, "tolerance")
    return out


def cell_diffs(ref: dict[str, dict], new: dict[str, dict], tol=None) -> list[CellDiff]:
    """The cells ok on both sides, in (scene, field, integrator, budget, seed) order."""
    noise = noise_of(list(ref.values()))
    rows = []
    for k, r in ref.items():
        n = new.get(k)
        if n is None or r["status"] != STATUS_OK or n["status"] != STATUS_OK:
            continue
        d_psnr = _metric(n, "psnr") - _metric(r, "psnr")
        d_ssim = _metric(n, "ssim") - _metric(r, "ssim")
        np_, ns, src = noise[configuration_key(r)]
        if tol is not None and src == "tolerance":
            np_, ns = tol
        if d_psnr == 0 and d_ssim == 0:
            status = EXACT
        elif abs(d_psnr) <= np_ and abs(d_ssim) <= ns:
            status = INSIDE
        else:
            status = OUTSIDE
        ran_at = ", ".join(
            f"{name} {str(a)[:12]}→{str(b)[:12]}"
            for name, (section, key) in RUN_KEYS.items()
            if (a := (r.get(section) or {}).get(key)) != (b := (n.get(section) or {}).get(key))
        )
        rows.append(
            CellDiff(
                str(r.get("scene")),
                str(r.get("field")),
                str(r.get("integrator")),
                str(r.get("budget")),
                int(r["seed"]),
                _metric(r, "psnr"),
                _metric(n, "psnr"),
                d_psnr,
                d_ssim,
                float(np_),
                float(ns),
                src,
                status,
                ran_at,
            )
        )
    rows.sort(key=lambda c: (c.scene, c.field, c.integrator, c.budget, c.seed))
    return rows


# --- Datasets and provenance ---


def _digests(records: list[dict]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for r in records:
        d = (r.get("dataset") or {}).get("files_sha256")
        if d:
            out.setdefault(str(r.get("scene")), set()).add(d)
    return out


def dataset_lines(ref: Side, new: Side) -> list[str]:
    """Per scene: the same dataset files on both sides, or which files differ (where both sides
    carry per-file digests), or only that the digests differ."""
    lines = []
    rd, nd = _digests(ref.records), _digests(new.records)
    for scene in sorted(set(rd) & set(nd)):
        if rd[scene] == nd[scene]:
            lines.append(f"- {scene}: same files ({', '.join(d[:12] for d in sorted(rd[scene]))})")
            continue
        head = (
            f"- {scene}: files differ (reference {', '.join(d[:12] for d in sorted(rd[scene]))}, "
            f"rerun {', '.join(d[:12] for d in sorted(nd[scene]))})"
        )
        a = next((ref.datasets[d] for d in sorted(rd[scene]) if d in ref.datasets), None)
        b = next((new.datasets[d] for d in sorted(nd[scene]) if d in new.datasets), None)
        if a is None or b is None:
            lines.append(head + "; per-file digests missing on one side: which files, unknown")
            continue
        diff = sorted(f for f in set(a) | set(b) if a.get(f) != b.get(f))
        named = ", ".join(diff[:MAX_FILES_NAMED])
        more = f" and {len(diff) - MAX_FILES_NAMED} more" if len(diff) > MAX_FILES_NAMED else ""
        lines.append(head + f": {len(diff)} of {len(set(a) | set(b))} files: {named}{more}")
    return lines


def _values(records: list[dict], section: str, key: str) -> list[str]:
    return sorted({str((r.get(section) or {}).get(key)) for r in records})


def provenance_lines(ref: Side, new: Side) -> list[str]:
    """The machine and version keys whose values differ between the sides."""
    lines = []
    for section, key in PROVENANCE_KEYS:
        a, b = _values(ref.records, section, key), _values(new.records, section, key)
        if a != b:
            short = (lambda v: v[:12]) if key == "commit" else (lambda v: v)
            lines.append(
                f"- {section}.{key}: reference {', '.join(map(short, a))}; "
                f"rerun {', '.join(map(short, b))}"
            )
    return lines


# --- The check ---


@dataclass
class Check:
    cells: list[CellDiff]
    verdicts: list[VerdictCheck]
    only_ref: list[str]
    only_new: list[str]
    failed: list[str]  # matched cells failed on a side
    lines: list[str]  # one screen: counts, what ran differently, what does not hold
    full: list[str] = None  # every cell's and every verdict's row
    geometry: list[VerdictCheck] = dataclass_field(default_factory=list)  # on GEOMETRY_VERDICTS

    @property
    def rechecked(self) -> list[VerdictCheck]:
        return [v for v in self.verdicts if v.outcome != NOT_RERUN]

    @property
    def geometry_rechecked(self) -> list[VerdictCheck]:
        return [v for v in self.geometry if v.outcome != NOT_RERUN]

    @property
    def partial(self) -> bool:
        """Part of the reference not rerun: its cells, or a verdict with a side missing."""
        return (
            bool(self.only_ref or self.failed)
            or len(self.rechecked) < len(self.verdicts)
            or len(self.geometry_rechecked) < len(self.geometry)
        )

    @property
    def exit_status(self) -> int:
        if any(v.outcome in (CHANGED, REVERSED) for v in self.verdicts + self.geometry):
            return 1
        return EXIT_PARTIAL if self.partial else 0


def _f(x: float, fmt: str) -> str:
    return "–" if x != x else format(x, fmt)


def check(ref: Side, new: Side, tol: tuple[float, float] | None = None) -> Check:
    """Compare ``new`` against ``ref``; :class:`Unusable` when no cell is on both sides."""
    rk, ref_dupes = by_key(ref.records)
    nk, new_dupes = by_key(new.records)
    common = sorted(set(rk) & set(nk), key=lambda k: label(rk[k]))
    if not common:
        raise Unusable(
            f"no cell of {new.label} has a configuration of {ref.label} "
            f"({len(rk)} and {len(nk)} cells): not reruns of the same sweep"
        )
    only_ref = sorted(label(rk[k]) for k in set(rk) - set(nk))
    only_new = sorted(label(nk[k]) for k in set(nk) - set(rk))
    failed = [
        f"{label(rk[k])}: reference {rk[k]['status']}, rerun {nk[k]['status']}"
        for k in common
        if STATUS_OK != rk[k]["status"] or nk[k]["status"] != STATUS_OK
    ]
    cells = cell_diffs(rk, nk, tol)
    common_new = {k: nk[k] for k in common}
    verdicts = verdict_checks(list(rk.values()), common_new)

    lines = [f"# Reproduction check: {new.label} against {ref.label}", ""]
    prov = provenance_lines(ref, new)
    if prov:
        lines += ["## What differs between the runs", "", *prov, ""]
    ds = dataset_lines(ref, new)
    if ds:
        lines += ["## Datasets", "", *ds, ""]
    n = {s: sum(c.status == s for c in cells) for s in (EXACT, INSIDE, OUTSIDE)}
    lines += [
        f"## Cells ({len(cells)} on both sides: {n[EXACT]} exact, {n[INSIDE]} inside noise, "
        f"{n[OUTSIDE]} outside)",
        "",
        "Noise: twice the reference's seed-to-seed std of the configuration where it ran "
        "several seeds, else the tolerance "
        f"(±{(tol or (TOLERANCE_PSNR_DB, TOLERANCE_SSIM))[0]:g} dB PSNR, "
        f"±{(tol or (TOLERANCE_PSNR_DB, TOLERANCE_SSIM))[1]:g} SSIM).",
        "",
    ]
    if cells:
        t = pd.DataFrame(
            [
                {
                    "scene": c.scene,
                    "field": c.field,
                    "integrator": c.integrator,
                    "budget": c.budget,
                    "seed": c.seed,
                    "ref PSNR": _f(c.ref_psnr, ".2f"),
                    "PSNR": _f(c.psnr, ".2f"),
                    "ΔPSNR": _f(c.d_psnr, "+.3f"),
                    "ΔSSIM": _f(c.d_ssim, "+.4f"),
                    "noise": f"±{c.noise_psnr:.3f} ({c.noise_from})",
                    "difference": c.status,
                    "ran at": c.ran_at,
                }
                for c in cells
            ]
        )
        lines += [t.to_markdown(index=False, disable_numparse=True), ""]
        d = np.abs([c.d_psnr for c in cells if c.d_psnr == c.d_psnr])
        if len(d):
            lines += [f"|ΔPSNR|: mean {d.mean():.3f} dB, max {d.max():.3f} dB.", ""]
    if failed:
        lines += ["Failed on a side:", "", *[f"- {x}" for x in failed], ""]
    for title, names in (
        ("Invalid records in the reference (ignored)", ref.problems),
        ("Invalid records in the rerun (ignored)", new.problems),
        ("Only in the reference (not rerun)", only_ref),
        ("Only in the rerun (not in the reference)", only_new),
        ("Seen twice (the first kept)", sorted(set(ref_dupes + new_dupes))),
    ):
        if names:
            lines += [f"{title}: {len(names)}", "", *[f"- {x}" for x in names], ""]
    vn = {s: sum(v.outcome == s for v in verdicts) for s in (HOLDS, CHANGED, REVERSED)}
    missing = sum(v.outcome == "not in rerun" for v in verdicts)
    lines += [
        f"## Verdicts of the reference's paired comparisons ({len(verdicts)}: {vn[HOLDS]} hold, "
        f"{vn[CHANGED]} changed, {vn[REVERSED]} reversed, {missing} not in the rerun)",
        "",
    ]
    if verdicts:
        t = pd.DataFrame(
            [
                {
                    "where": v.context,
                    v.same: v.value,
                    "A": v.a,
                    "B": v.b,
                    "reference ΔPSNR [95% CI]": f"{v.ref.mean:+.2f} [{v.ref.low:+.2f}, "
                    f"{v.ref.high:+.2f}]",
                    "reference: A is": v.ref.verdict,
                    "rerun ΔPSNR [95% CI]": "–"
                    if v.new is None
                    else f"{v.new.mean:+.2f} [{v.new.low:+.2f}, {v.new.high:+.2f}]",
                    "rerun: A is": "–" if v.new is None else v.new.verdict,
                    "verdict": v.outcome,
                }
                for v in verdicts
            ]
        )
        cols = ["where", "field", "integrator"] + [c for c in t.columns if c not in V.KEYS][1:]
        t = t.reindex(columns=cols).astype(object).fillna("")
        lines += [t.to_markdown(index=False, disable_numparse=True), ""]
    geometry = [
        (m, v) for m in GEOMETRY_VERDICTS for v in verdict_checks(list(rk.values()), common_new, m)
    ]
    lines += geometry_verdict_lines(geometry)
    c = Check(cells, verdicts, only_ref, only_new, failed, [], lines, [v for _, v in geometry])
    c.lines = short_lines(c, ref, new, (prov, ds), tol, len(rk), ref_dupes + new_dupes)
    return c


def geometry_verdict_lines(checks: list[tuple[str, VerdictCheck]]) -> list[str]:
    """The geometry verdicts' section (lower is better: A is better where A − B < 0), or the
    line that the reference carries no geometry (records written before it)."""
    vn = {s: sum(v.outcome == s for _, v in checks) for s in (HOLDS, CHANGED, REVERSED)}
    missing = sum(v.outcome == "not in rerun" for _, v in checks)
    head = "## Verdicts of the reference's geometry comparisons"
    if not checks:
        return [head, "", "Geometry not in the reference (its records carry no geometry).", ""]
    rows = [
        {
            "where": v.context,
            "figure": metric,
            v.same: v.value,
            "A": v.a,
            "B": v.b,
            "reference Δ [95% CI]": f"{v.ref.mean:+.4f} [{v.ref.low:+.4f}, {v.ref.high:+.4f}]",
            "reference: A is": V.lower_is_better_verdict(v.ref),
            "rerun Δ [95% CI]": "–"
            if v.new is None
            else f"{v.new.mean:+.4f} [{v.new.low:+.4f}, {v.new.high:+.4f}]",
            "rerun: A is": "–" if v.new is None else V.lower_is_better_verdict(v.new),
            "verdict": v.outcome,
        }
        for metric, v in checks
    ]
    t = pd.DataFrame(rows)
    cols = ["where", "figure", "field", "integrator"]
    t = t.reindex(columns=cols + [c for c in t.columns if c not in cols])
    return [
        f"{head} ({len(checks)}: {vn[HOLDS]} hold, {vn[CHANGED]} changed, {vn[REVERSED]} "
        f"reversed, {missing} not in the rerun)",
        "",
        t.astype(object).fillna("").to_markdown(index=False, disable_numparse=True),
        "",
    ]


def _named(items: list[str], what: str) -> list[str]:
    """Up to :data:`MAX_NAMED` items as a list, the rest counted."""
    more = len(items) - MAX_NAMED
    return [f"- {x}" for x in items[:MAX_NAMED]] + (
        [f"- and {more} more {what} (--full)"] if more > 0 else []
    )


def short_lines(
    c: Check, ref: Side, new: Side, differ: tuple, tol, n_ref: int, dupes: list[str]
) -> list[str]:
    """The check on one screen: what differs, the cells' and verdicts' counts, how the cells ran
    differently, and only the cells and verdicts that do not hold."""
    n = {s: sum(x.status == s for x in c.cells) for s in (EXACT, INSIDE, OUTSIDE)}
    vn = {s: sum(v.outcome == s for v in c.verdicts) for s in (HOLDS, CHANGED, REVERSED)}
    tol = tol or (TOLERANCE_PSNR_DB, TOLERANCE_SSIM)
    lines = [f"# Reproduction check: {new.label} against {ref.label}", ""]
    for title, part in zip(("What differs between the runs:", "Datasets:"), differ, strict=True):
        if part:
            lines += [title, "", *part, ""]
    d = np.abs([x.d_psnr for x in c.cells if x.d_psnr == x.d_psnr])
    lines += [
        f"- cells: {len(c.cells)} of the reference's {n_ref} rerun and ok on both sides: "
        f"{n[EXACT]} exact, {n[INSIDE]} inside noise, {n[OUTSIDE]} outside"
        + (f" (|ΔPSNR| mean {d.mean():.3f} dB, max {d.max():.3f} dB)" if len(d) else ""),
        f"- not rerun: {len(c.only_ref)} cells of the reference; failed on a side: "
        f"{len(c.failed)}; only in the rerun: {len(c.only_new)}",
        f"- noise: the reference's seed spread (2σ) where it ran several seeds, else "
        f"±{tol[0]:g} dB PSNR, ±{tol[1]:g} SSIM",
    ]
    ran = {}
    for x in c.cells:
        if x.ran_at:
            ran[x.ran_at] = ran.get(x.ran_at, 0) + 1
    lines += [f"- ran differently: {k} ({v} cells)" for k, v in sorted(ran.items())]
    lines += [
        f"- verdicts: {len(c.rechecked)} of the reference's {len(c.verdicts)} rechecked: "
        f"{vn[HOLDS]} hold, {vn[CHANGED]} changed, {vn[REVERSED]} reversed; "
        f"{len(c.verdicts) - len(c.rechecked)} not rechecked (a side of the pair not rerun)",
    ]
    if c.geometry:
        gn = {s: sum(v.outcome == s for v in c.geometry) for s in (HOLDS, CHANGED, REVERSED)}
        lines.append(
            f"- geometry verdicts ({', '.join(GEOMETRY_VERDICTS)}): {len(c.geometry_rechecked)} "
            f"of {len(c.geometry)} rechecked: {gn[HOLDS]} hold, {gn[CHANGED]} changed, "
            f"{gn[REVERSED]} reversed"
        )
    for what, k in (
        ("invalid records in the reference (ignored)", len(ref.problems)),
        ("invalid records in the rerun (ignored)", len(new.problems)),
        ("cells seen twice (the first kept)", len(set(dupes))),
    ):
        if k:
            lines.append(f"- {what}: {k}")
    lines.append("")
    outside = [
        f"{x.scene} {x.field} × {x.integrator} {x.budget} s{x.seed}: {outside_text(x)}"
        for x in c.cells
        if x.status == OUTSIDE
    ]
    if outside:
        lines += ["Cells outside noise:", "", *_named(outside, "cells"), ""]
    if c.failed:
        lines += ["Failed on a side:", "", *_named(c.failed, "cells"), ""]
    bad = [
        f"{v.context} {v.value}: {v.a} vs {v.b} {v.ref.verdict} -> {v.new.verdict} ({v.outcome})"
        for v in c.verdicts + c.geometry
        if v.outcome in (CHANGED, REVERSED)
    ]
    if bad:
        lines += ["Verdicts that do not hold:", "", *_named(bad, "verdicts"), ""]
    lines += ["Every cell's and every verdict's row: --full (or -o FILE).", ""]
    return lines


def outside_text(x: CellDiff) -> str:
    """What put a cell outside the noise: ΔPSNR, ΔSSIM or both, each with its noise."""
    parts = []
    if abs(x.d_psnr) > x.noise_psnr:
        parts.append(f"ΔPSNR {x.d_psnr:+.3f} (noise ±{x.noise_psnr:.3f})")
    if abs(x.d_ssim) > x.noise_ssim:
        parts.append(f"ΔSSIM {x.d_ssim:+.4f} (noise ±{x.noise_ssim:.4f})")
    if not parts:  # a side's metric missing (NaN)
        parts.append(f"ΔPSNR {x.d_psnr:+.3f}, ΔSSIM {x.d_ssim:+.4f}")
    return "; ".join(parts) + f", {x.noise_from}"


def summary(c: Check) -> str:
    """The last line: the cells, and how many of the reference's verdicts were rechecked."""
    n = {s: sum(x.status == s for x in c.cells) for s in (EXACT, INSIDE, OUTSIDE)}
    bad = [v for v in c.verdicts + c.geometry if v.outcome in (CHANGED, REVERSED)]
    partial = (
        f" (exit {EXIT_PARTIAL}: part of the reference was not rerun; rerun its missing cells "
        "to check everything)"
        if c.partial and not bad
        else ""
    )
    head = (
        f"[nvs-report compare] {len(c.cells)} cells: {n[EXACT]} exact, {n[INSIDE]} inside noise, "
        f"{n[OUTSIDE]} outside; only in reference {len(c.only_ref)}, only in rerun "
        f"{len(c.only_new)}; {len(c.rechecked)} of {len(c.verdicts)} verdicts rechecked"
        + (
            f" and {len(c.geometry_rechecked)} of {len(c.geometry)} on geometry"
            if c.geometry
            else ""
        )
        + ", "
        + (
            f"{len(bad)} do not hold: "
            + "; ".join(
                f"{v.context} {v.value}: {v.a} vs {v.b} {v.ref.verdict} -> "
                f"{v.new.verdict if v.new else '?'}"
                for v in bad
            )
            if bad
            else "all hold"
        )
        + partial
    )
    return head
