"""Shared pytest fixtures.

Generated scene datasets are small (32x32) and built once per test session under a
session-scoped cache folder; the cache is keyed by the scene config, so fixtures that ask
for the same config share one dataset.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

# Before anything imports torch: idle OpenMP workers sleep here as in the console scripts
# (nvsbench.bench.cell.threads), so the suite does not spin beside other work.
import nvsbench.bench  # noqa: F401

CONFIGS = Path(__file__).resolve().parent.parent / "configs"

# Tiny but complete datasets: every split present, views from all around.
TINY_SCENE = {"resolution": 32, "n_train": 8, "n_val": 2, "n_test": 2}


def scene_config(name: str, **overrides) -> dict:
    """``configs/scene/<name>.yaml`` as a plain dict, with overrides applied."""
    cfg = yaml.safe_load((CONFIGS / "scene" / f"{name}.yaml").read_text())
    cfg.update(overrides)
    return cfg


@pytest.fixture(scope="session")
def scene_cache(tmp_path_factory) -> Path:
    """One dataset cache folder for the whole session."""
    return tmp_path_factory.mktemp("scene_cache")


@pytest.fixture(scope="session")
def lego_brick_32(scene_cache):
    """``BlenderDataset`` of ``lego_brick`` at 32x32: 8 train, 2 val, 2 test views."""
    from nvsbench.scenes.generate import load_scene

    return load_scene(scene_config("lego_brick", **TINY_SCENE), scene_cache)


@pytest.fixture(scope="session")
def lego_truck_32(scene_cache):
    """``BlenderDataset`` of ``lego_truck`` at 32x32: 8 train, 2 val, 2 test views."""
    from nvsbench.scenes.generate import load_scene

    return load_scene(scene_config("lego_truck", **TINY_SCENE), scene_cache)
