"""The 1D study: tidy table, report files, Hydra leaves the working directory alone."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from nvsbench.bench.oned import CONFIG_DIR, headline, run_study, write_report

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
    code = "from bench.oned import main; main()"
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
