"""Benchmark suites on disk: which scenes of a suite (NeRF-synthetic) a folder holds.

    nvs-bench -m experiment=nerf_synthetic suite_root=/data/nerf_synthetic

A suite root holds one Blender-format folder per scene (``ROOT/lego/transforms_train.json``, ...).
:func:`discover` lists the suite's scenes found there and those missing; the OmegaConf resolver
``${nerf_synthetic_scenes:ROOT}`` (registered by :func:`register_resolvers`, which ``nvs-bench``
calls at import) turns that into the comma-separated sweep ``lego,ship`` that
``configs/experiment/nerf_synthetic.yaml`` puts in ``hydra.sweeper.params``. So a sweep has one
cell per scene found, and a missing scene is neither run nor recorded as a failed cell: it is
named once, on stderr, when the sweep is planned.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

from omegaconf import OmegaConf

# The eight scenes of NeRF-synthetic (Mildenhall et al. 2020), in the dataset's own naming.
NERF_SYNTHETIC_SCENES = ("chair", "drums", "ficus", "hotdog", "lego", "materials", "mic", "ship")
# The file that marks a scene folder (the training split of the Blender format).
SCENE_MARKER = "transforms_train.json"
# Resolver names used in configs/experiment/nerf_synthetic.yaml: the sweep over found scenes,
# and one scene's folder.
RESOLVER = "nerf_synthetic_scenes"
PATH_RESOLVER = "nerf_synthetic_path"
# Key a suite scene's config carries (scene.suite); its location is then not part of its identity.
SUITE_KEY = "suite"
# Top-level config key naming where the suite sits on this machine (not part of any identity).
ROOT_KEY = "suite_root"


class SuiteError(ValueError):
    """The suite root is missing, unreadable, or holds none of the suite's scenes."""


def discover(root, names: Sequence[str] = NERF_SYNTHETIC_SCENES) -> tuple[list[str], list[str]]:
    """(found, missing) scene names under ``root``, each in the order of ``names``.

    A scene is found when ``root/NAME/transforms_train.json`` exists; other folders are ignored.
    Raises :class:`SuiteError` when ``root`` is unset, absent, not a folder or unreadable.
    """
    if root is None or str(root).strip() in ("", "None", "null"):
        raise SuiteError(
            "suite_root is not set: pass suite_root=DIR, the folder holding "
            + "/ ".join(names[:3])
            + "/ ... (e.g. the unzipped nerf_synthetic/)"
        )
    path = Path(os.path.expanduser(str(root)))
    if not path.is_dir():
        raise SuiteError(f"suite_root={root}: no such folder; pass the folder holding chair/ ...")
    try:
        entries = {p.name for p in path.iterdir()}
    except OSError as e:
        raise SuiteError(f"suite_root={root}: cannot read the folder ({e.strerror})") from e
    found = [n for n in names if n in entries and (path / n / SCENE_MARKER).is_file()]
    missing = [n for n in names if n not in found]
    return found, missing


# Roots whose missing scenes were already reported in this process (the sweeper can resolve
# its params more than once; the message is for the user, once).
_REPORTED: set[str] = set()


def _exit(message: str) -> None:
    print(f"nvs-bench: {message}", file=sys.stderr)
    sys.exit(2)


def sweep_scenes(root) -> str:
    """Comma-separated scene names found under ``root`` (a Hydra sweep), missing ones named once.

    Exits with a one-line message (status 2) when ``root`` is unusable or holds no scene: the
    resolver runs while Hydra plans the sweep, before any cell, and a traceback there would hide
    the one thing the user must fix.
    """
    try:
        found, missing = discover(root)
        if not found:
            raise SuiteError(
                f"suite_root={root}: none of {', '.join(NERF_SYNTHETIC_SCENES)} found (each "
                f"needs NAME/{SCENE_MARKER})"
            )
    except SuiteError as e:
        _exit(str(e))
    key = str(Path(os.path.expanduser(str(root))).resolve())
    if missing and key not in _REPORTED:
        _REPORTED.add(key)
        print(
            f"[nvs-bench] nerf_synthetic: {len(found)} of {len(NERF_SYNTHETIC_SCENES)} scenes "
            f"under {root}; skipping missing {', '.join(missing)}",
            file=sys.stderr,
        )
    return ",".join(found)


def scene_path(root, name) -> str | None:
    """``root/name`` when that suite scene is there; else a one-line exit (status 2), so a
    single cell (no ``-m``) with a wrong ``suite_root`` or ``suite_scene`` stops before it runs.

    An unset ``root`` gives ``None`` (as ``scene.path: null`` in ``configs/scene/blender.yaml``),
    so the experiment's config composes and resolves without one; a sweep is stopped by
    :func:`sweep_scenes` and a single cell by the loader's "needs 'path'" error.
    """
    if root is None:
        return None
    try:
        found, _ = discover(root)
    except SuiteError as e:
        _exit(str(e))
    if str(name) not in found:
        _exit(
            f"suite_scene={name}: no {name}/{SCENE_MARKER} under suite_root={root} "
            f"(found: {', '.join(found) or 'none'})"
        )
    return str(Path(os.path.expanduser(str(root))) / str(name))


def register_resolvers() -> None:
    """Register ``${nerf_synthetic_scenes:ROOT}`` and ``${nerf_synthetic_path:ROOT,NAME}``
    (idempotent)."""
    for name, fn in ((RESOLVER, sweep_scenes), (PATH_RESOLVER, scene_path)):
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


def location_free(conf: dict) -> dict:
    """A cell's identity without where the suite sits on this machine.

    Drops the top-level ``suite_root`` and, for a suite scene (``scene.suite`` set), its
    ``scene.path``: the scene is named by ``scene.name`` and its files by the record's dataset
    digest, so records of one cell made on machines with the suite in different folders share
    one config hash and merge. ``conf`` is the resolved config as a plain dict; changed in place
    and returned.
    """
    conf.pop(ROOT_KEY, None)
    scene = conf.get("scene") or {}
    if scene.get(SUITE_KEY):
        scene.pop("path", None)
    return conf
