"""``nvs-oned``: the 1D integrator study (:mod:`nvsbench.bench.oned.study`) and its report
(:mod:`nvsbench.bench.oned.report`).

    nvs-oned                                  # results/oned/oned.md, oned.csv, oned_*.png
    nvs-oned out=reports overwrite=true       # the committed reports/oned.md
    nvs-oned out=DIR n_values=[8,32] seeds=5
"""

from __future__ import annotations

import time

import hydra
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from nvsbench.bench.oned.report import write_report
from nvsbench.bench.oned.study import CONFIG_DIR, CONFIG_PATH, run_floor_study, run_study


def run_and_write(cfg) -> pd.DataFrame:
    t0 = time.perf_counter()
    df = run_study(cfg)
    floor_df = run_floor_study(cfg) if cfg.get("floor_study") is not None else None
    seconds = time.perf_counter() - t0
    md = write_report(df, cfg, cfg.out, seconds=seconds, floor_df=floor_df)
    print(f"nvs-oned: {len(df)} rows in {seconds:.1f} s -> {md}")
    return df


def run_from_bench(cfg: DictConfig) -> pd.DataFrame:
    """Entry for ``nvs-bench experiment=oned``: this study's config with ``out=cfg.oned_out``."""
    study = OmegaConf.load(CONFIG_DIR / "oned.yaml")
    study.pop("defaults", None)
    study.pop("hydra", None)
    study.out = cfg.get("oned_out", study.out)
    return run_and_write(study)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="oned")
def hydra_main(cfg: DictConfig) -> None:
    run_and_write(cfg)


def main() -> None:
    """``nvs-oned``: a misused command line or config is refused in one line (exit 2) before
    the study runs (``nvsbench.bench.config.entry``)."""
    from nvsbench.bench.config.entry import hydra_preflight
    from nvsbench.bench.config.schema import check_oned

    hydra_preflight("nvs-oned", "oned", check_oned)
    hydra_main()


__all__ = ["run_and_write", "run_from_bench", "main"]


if __name__ == "__main__":
    main()
