"""Matching the cells of two runs by configuration, and rechecking a reference's paired
verdicts on a rerun (``nvs-report compare``, :mod:`nvsbench.bench.records.reproduce`).

A cell's configuration is its identity config less the keys that name the machine
(:data:`MACHINE_KEYS`), so a cell at another device is the same cell. Every paired comparison of
the reference (the report's, :func:`nvsbench.bench.stats.verdicts.method_pairs`) is recomputed
on the rerun's matching cells over the (seed, view) pairs it has, and its verdict holds, changes
or reverses.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from nvsbench.bench.records.results import STATUS_OK, config_hash
from nvsbench.bench.stats import verdicts as V

# Identity-config keys that name the machine, not the measurement: cells match without them.
MACHINE_KEYS = ("device",)
HOLDS, CHANGED, REVERSED = "holds", "CHANGED", "REVERSED"
NOT_RERUN = "not in rerun"
# The geometry figures whose paired verdicts are rechecked (stats/geometry.py; lower is better).
GEOMETRY_VERDICTS = ("depth_error", "floaters")


# --- Matching cells ---


def match_key(rec: dict) -> str:
    """A cell's configuration, whatever machine ran it: the identity config's hash without
    :data:`MACHINE_KEYS`."""
    conf = {k: v for k, v in rec["config"].items() if k not in MACHINE_KEYS}
    return config_hash(conf)


def configuration_key(rec: dict) -> str:
    """The configuration a cell is one seed of."""
    conf = {k: v for k, v in rec["config"].items() if k not in (*MACHINE_KEYS, "seed")}
    return config_hash(conf)


def by_key(records: list[dict]) -> tuple[dict[str, dict], list[str]]:
    """``{match_key: record}`` and the cells seen twice (the first is kept)."""
    out, dupes = {}, []
    for r in records:
        k = match_key(r)
        if k in out:
            dupes.append(r["cell"])
            continue
        out[k] = r
    return out, dupes


def label(rec: dict) -> str:
    return f"{rec.get('scene')}/{rec['cell']}"


# --- Verdicts ---


def _frame(records: list[dict], metric: str = "psnr") -> pd.DataFrame:
    """One row per ok record: what the report's paired comparisons group and pair on (the
    per-view ``metric``, PSNR unless named; views without it are left out)."""
    rows = []
    for r in records:
        if r["status"] != STATUS_OK:
            continue
        pv = (r.get("metrics") or {}).get("per_view") or []
        rows.append(
            {
                "scene": r.get("scene"),
                "budget": r.get("budget"),
                "field": r.get("field"),
                "integrator": r.get("integrator"),
                "n_color": ((r.get("config") or {}).get("integrator") or {}).get("n_color"),
                "seed": r["seed"],
                "key": match_key(r),
                "per_view": {
                    (r["seed"], i): v[metric] for i, v in enumerate(pv) if v.get(metric) is not None
                },
            }
        )
    return pd.DataFrame(rows)


def _pooled(g: pd.DataFrame) -> dict:
    out: dict = {}
    for pv in g.per_view:
        out.update(pv)
    return out


@dataclass
class VerdictCheck:
    context: str  # scene, budget (and n_color when swept)
    same: str  # "field" or "integrator"
    value: str
    a: str
    b: str
    ref: V.Comparison
    new: V.Comparison | None  # None: a side of the pair is not in the rerun
    outcome: str  # HOLDS | CHANGED | REVERSED | "not in rerun"


def _outcome(ref: str, new: str) -> str:
    if ref == new:
        return HOLDS
    if {ref, new} == {V.BETTER, V.WORSE}:
        return REVERSED
    return CHANGED


def verdict_checks(
    ref_records: list[dict], new_by_key: dict[str, dict], metric: str = "psnr"
) -> list[VerdictCheck]:
    """Every paired comparison of the reference (as its report makes them: per scene and budget,
    within each colour budget when one was swept), and the same pair's on the rerun's matching
    cells, over the (seed, view) pairs the rerun has; on PSNR, or on the per-view ``metric``
    (a reference without it gives none)."""
    ref = _frame(ref_records, metric)
    if ref.empty:
        return []
    new = _frame(list(new_by_key.values()), metric)
    new_pv = dict(zip(new.key, new.per_view, strict=True)) if not new.empty else {}
    out = []
    for (scene, budget), sg in ref.groupby(["scene", "budget"], sort=True):
        swept = int(sg.groupby(["field", "integrator"]).n_color.nunique(dropna=True).max()) > 1
        parts = sg.groupby("n_color") if swept else [(None, sg)]
        for n_color, g in parts:
            ctx = f"{scene} {budget}" + (f" n_color={int(n_color)}" if swept else "")
            for same, value, a_name, b_name, grp in V.method_pairs(g):
                other = "integrator" if same == "field" else "field"
                ga, gb = grp[grp[other] == a_name], grp[grp[other] == b_name]
                ra, rb = V.paired_samples(_pooled(ga), _pooled(gb))
                if not len(ra):
                    continue
                c_ref = V.compare(ra, rb)
                na = {}
                nb = {}
                for k in ga.key:
                    na.update(new_pv.get(k, {}))
                for k in gb.key:
                    nb.update(new_pv.get(k, {}))
                xa, xb = V.paired_samples(na, nb)
                if not len(xa):
                    out.append(
                        VerdictCheck(ctx, same, value, a_name, b_name, c_ref, None, NOT_RERUN)
                    )
                    continue
                c_new = V.compare(xa, xb)
                outcome = _outcome(c_ref.verdict, c_new.verdict)
                out.append(VerdictCheck(ctx, same, value, a_name, b_name, c_ref, c_new, outcome))
    return out
