"""``nvs-scene``: render a generated scene to a Blender-format dataset.

    nvs-scene scene=lego_truck out=DIR                 # 64x64, 100 train / 10 val / 25 test
    nvs-scene scene=lego_glass out=DIR scene.resolution=128 overwrite=true

The config is ``configs/scene_cli.yaml`` (defaults ``scene: lego_truck``); Hydra writes
nothing into the working directory.
"""

from __future__ import annotations

import time

import hydra
from omegaconf import DictConfig, OmegaConf

from nvsbench.configs import CONFIG_DIR

CONFIG_PATH = str(CONFIG_DIR)


def run(cfg: DictConfig) -> dict:
    """Generate the dataset described by ``cfg`` (``scene``, ``out``, ``overwrite``)."""
    from nvsbench.scenes.generate import digest_note, generate_dataset, read_metadata

    scene = OmegaConf.to_container(cfg.scene, resolve=True)
    t0 = time.perf_counter()
    stats = generate_dataset(scene, cfg.out, overwrite=bool(cfg.overwrite))
    total = time.perf_counter() - t0
    res = scene.get("resolution")
    print(
        f"nvs-scene: {scene['name']} {res}x{res}, {stats['n_views']} views -> {cfg.out} "
        f"in {total:.2f} s (rendering and writing {stats['seconds']:.2f} s)"
    )
    note = digest_note(scene, read_metadata(cfg.out))
    if note:
        print(f"nvs-scene: {note}")
    return stats


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="scene_cli")
def hydra_main(cfg: DictConfig) -> None:
    run(cfg)


def main() -> None:
    """``nvs-scene``: a misused command line or config is refused in one line (exit 2) before
    anything is rendered (``nvsbench.bench.config.entry``)."""
    from nvsbench.bench.config.entry import hydra_preflight
    from nvsbench.bench.config.schema import check_scene_cli

    hydra_preflight("nvs-scene", "scene_cli", check_scene_cli)
    hydra_main()


if __name__ == "__main__":
    main()
