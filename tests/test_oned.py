"""The 1D study: tidy table, report files, Hydra leaves the working directory alone."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from nvsbench.bench.oned.findings import (
    FALLS_FACTOR,
    floor_findings,
    gap_term_finding,
    gradient_findings,
    trend,
)
from nvsbench.bench.oned.report import write_report
from nvsbench.bench.oned.study import CONFIG_DIR, headline, run_study

COLUMNS = {
    "scene",
    "estimator",
    "n",
    "mode",
    "seed",
    "exact_r",
    "exact_g",
    "exact_b",
    "estimate_r",
    "estimate_g",
    "estimate_b",
    "abs_error",
    "grad_error",
    "grad_error_rgb",
    "density_evals",
    "color_evals",
}


def small_cfg(tmp_path):
    cfg = OmegaConf.load(CONFIG_DIR / "oned.yaml")
    cfg.pop("defaults")
    cfg.pop("hydra")
    cfg.out = str(tmp_path / "out")
    cfg.n_values = [4, 16]
    cfg.table_n = [4, 16]
    cfg.seeds = 3
    cfg.figure_n = 8
    return cfg


def test_run_study_tidy_rows(tmp_path):
    cfg = small_cfg(tmp_path)
    df = run_study(cfg)
    assert COLUMNS <= set(df.columns)
    n_est = len(cfg.estimators)
    n_stoch = sum(bool(s.stochastic) for s in cfg.estimators.values())
    assert len(df) == len(cfg.scenes) * len(cfg.n_values) * (n_est + n_stoch * cfg.seeds)
    assert np.isfinite(df[["abs_error", "grad_error"]].to_numpy()).all()
    # Every estimator spends exactly N colour evaluations on the ray.
    assert (df["color_evals"] == df["n"]).all()
    # The exact colour is the same on every row of a scene.
    assert (df.groupby("scene")["exact_r"].nunique() == 1).all()
    # The deterministic estimator has one row per N, the stochastic ones 1 + seeds.
    det = df[df["estimator"] == "ours_trapezoid"]
    assert set(det["mode"]) == {"eval"} and len(det) == len(cfg.scenes) * len(cfg.n_values)
    h = headline(df)
    assert set(h["estimator"]) == set(cfg.estimators)
    md = write_report(df, cfg, cfg.out)
    text = md.read_text()
    for scene in cfg.scenes:
        assert f"## {scene}" in text
    for f in ("oned.csv", "oned_error.png", "oned_grad_error.png", "oned_p_of_t.png"):
        assert (Path(cfg.out) / f).stat().st_size > 0


def test_cli_writes_only_into_out(tmp_path):
    work = tmp_path / "cwd"
    work.mkdir()
    out = tmp_path / "report"
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    code = "from bench.oned.cli import main; main()"
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            code,
            f"out={out}",
            "n_values=[4]",
            "seeds=2",
            "table_n=[4]",
            "figure_n=4",
            "scenes=[wall]",
            "floor_study.n_values=[8]",
            "floor_study.seeds=2",
            "floor_study.floors=[0.0,1.0e-3]",
        ],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert list(work.iterdir()) == []
    assert {
        "oned.csv",
        "oned_floor.csv",
        "oned.md",
        "oned_error.png",
        "oned_grad_error.png",
        "oned_p_of_t.png",
    } <= {p.name for p in out.iterdir()}
    assert "## SIGMA_FLOOR" in (out / "oned.md").read_text()


def headline_rows(values: dict) -> pd.DataFrame:
    """A headline table ``{(scene, estimator, n): mean}`` (std NaN, as for deterministic rows)."""
    return pd.DataFrame(
        [
            {"scene": s, "estimator": e, "n": n, "mean": v, "std": np.nan}
            for (s, e, n), v in values.items()
        ]
    )


def test_trend_uses_the_falls_factor_both_ways():
    assert trend(1.0, 1.0 / FALLS_FACTOR) == "falls"
    assert trend(1.0, 0.9 / FALLS_FACTOR + 0.1) == "flat"
    assert trend(1.0, FALLS_FACTOR) == "grows"


def test_gradient_findings_follow_the_numbers_and_flip_with_them():
    a_converges = {
        ("s", "A", 8): 1.0,
        ("s", "A", 128): 0.01,
        ("s", "B", 8): 1.0,
        ("s", "B", 128): 0.9,
    }
    (line,) = gradient_findings(headline_rows(a_converges), ["s"], [8, 128], ["A", "B"])
    assert "lowest at N=128: A (0.01), 90× below the next, B (0.9)" in line
    assert "falls by 2× or more for A; not for B." in line
    b_converges = {
        ("s", "A", 8): 1.0,
        ("s", "A", 128): 0.95,
        ("s", "B", 8): 1.0,
        ("s", "B", 128): 0.001,
    }
    (line,) = gradient_findings(headline_rows(b_converges), ["s"], [8, 128], ["A", "B"])
    assert "lowest at N=128: B (0.001)" in line and "for B; not for A." in line
    both = {**a_converges, ("s", "B", 128): 0.02}
    (line,) = gradient_findings(headline_rows(both), ["s"], [8, 128], ["A", "B"])
    assert line.endswith("for every estimator.")


def test_gap_term_finding_names_only_profiles_that_dj_fixes():
    vals = {
        ("wall", "ours_unbiased", 8): 1.36,
        ("wall", "ours_unbiased", 128): 1.37,
        ("wall", "ours_unbiased_dj", 8): 0.05,
        ("wall", "ours_unbiased_dj", 128): 0.01,
        ("fog", "ours_unbiased", 8): 0.06,
        ("fog", "ours_unbiased", 128): 0.002,
        ("fog", "ours_unbiased_dj", 8): 0.06,
        ("fog", "ours_unbiased_dj", 128): 0.002,
    }
    (line, _) = gap_term_finding(headline_rows(vals), ["fog", "wall"], [8, 128])
    assert line.startswith("On wall ours_unbiased's error does not fall")
    vals[("wall", "ours_unbiased_dj", 128)] = 0.04  # no longer falls by the factor
    (line, _) = gap_term_finding(headline_rows(vals), ["fog", "wall"], [8, 128])
    assert line.startswith("No profile here")


def floor_rows(means: dict, spread: float = 0.01, seeds: int = 4) -> pd.DataFrame:
    """Train-mode SIGMA_FLOOR rows ``{(estimator, floor, n): mean}``: seeds at mean ± spread."""
    rows = []
    for (est, floor, n), m in means.items():
        for s in range(seeds):
            err = m + spread * (1 if s % 2 else -1)
            rows.append(
                {
                    "estimator": est,
                    "floor": floor,
                    "n": n,
                    "mode": "train",
                    "seed": s,
                    "grad_error": err,
                }
            )
    return pd.DataFrame(rows)


def test_floor_findings_follow_the_table_and_flip_with_it():
    means = {
        ("ours_unbiased", 0.0, 8): 1.36,
        ("ours_unbiased", 0.0, 10000): 0.25,
        ("ours_unbiased", 1e-3, 8): 1.36,
        ("ours_unbiased", 1e-3, 10000): 1.36,
        ("ours_mis", np.nan, 8): 0.84,
        ("ours_mis", np.nan, 10000): 0.0007,
    }
    text = " ".join(floor_findings(floor_rows(means), 128))
    assert "At N ≤ 128 (the summary tables' budgets) every floor gives the same error" in text
    assert (
        "falls by 2× or more for ours_mis (no IFT) (0.84 → 0.0007), floor 0 (1.36 → 0.25)" in text
    )
    assert "not for floor 0.001 (1.36 → 1.36)" in text
    means[("ours_unbiased", 1e-3, 8)] = 2.0  # the floors now disagree at a training budget
    means[("ours_unbiased", 0.0, 10000)] = 1.3  # and floor 0 no longer converges
    text = " ".join(floor_findings(floor_rows(means), 128))
    assert "At N ≤ 128 the floors' errors differ (1.36–2)" in text
    assert "not for floor 0 (1.36 → 1.3), floor 0.001" in text
