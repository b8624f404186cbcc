"""Result records -> one pandas frame (a row per cell), and the frame's configuration helpers.

:func:`load_frame` reads every record under a results folder; the report's tables and sections
group its rows by configuration (field, integrator and, when it was swept, n_color).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from nvsbench.bench.records.results import STATUS_OK, find_records


def load_frame(results_dir: Path) -> tuple[pd.DataFrame, list[dict], list[str]]:
    """The frame of every record under ``results_dir``, the records, and the invalid ones."""
    records, problems = find_records(results_dir)
    return records_frame(records), records, problems


def records_frame(records: list[dict]) -> pd.DataFrame:
    """A row per record (a results folder's, or a reference file's compact records)."""
    rows = []
    for r in records:
        ok = r["status"] == STATUS_OK
        m, t = r.get("metrics", {}), r.get("timing", {})
        ev = r.get("eval_counts", {})
        rows.append(
            {
                "scene": r.get("scene"),
                "field": r.get("field"),
                "integrator": r.get("integrator"),
                "budget": r.get("budget"),
                "seed": r.get("seed"),
                "status": r["status"],
                "psnr": m.get("psnr") if ok else np.nan,
                "ssim": m.get("ssim") if ok else np.nan,
                "lpips": m["lpips"] if ok and m.get("lpips") is not None else np.nan,
                "train_s": t.get("train_s", np.nan),
                "render_ms": 1000 * t["render_s_per_image"]
                if "render_s_per_image" in t
                else np.nan,
                "color_evals": ev.get("color_evals_per_ray", np.nan),
                "density_evals": ev.get("density_evals_per_ray", np.nan),
                "n_color": (r.get("config", {}).get("integrator") or {}).get("n_color"),
                "steps": (r.get("train") or {}).get("steps_done"),
                "rays_per_s": (r.get("train") or {}).get("rays_per_s", np.nan),
                "n_params": r.get("n_params"),
                "error": r.get("error", ""),
                "curve": r.get("curve"),
                "per_view": {
                    (r.get("seed"), i): v["psnr"]
                    for i, v in enumerate(m.get("per_view") or [])
                    if ok and "psnr" in v
                },
                "dir": r.get("_dir"),
            }
        )
    return pd.DataFrame(rows)


def budget_swept(df: pd.DataFrame) -> bool:
    """True when one field × integrator pair ran at several colour budgets (n_color)."""
    if df.empty:
        return False
    return int(df.groupby(["field", "integrator"]).n_color.nunique(dropna=True).max()) > 1


def config_keys(df: pd.DataFrame) -> list[str]:
    """The columns that name one configuration (its seeds are repeats of it)."""
    return ["field", "integrator"] + (["n_color"] if budget_swept(df) else [])


def pooled_per_view(g: pd.DataFrame, column: str = "per_view") -> dict:
    """``{(seed, view): psnr}`` (or the per-view map in ``column``) over every seed's record
    of one configuration."""
    out: dict = {}
    for pv in g[column]:
        out.update(pv or {})
    return out
