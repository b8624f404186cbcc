"""The wheel ships every package and config: what setup.py finds covers the folders.

(scripts/wheel_check.sh, run by .ci/run, builds the wheel and runs it outside the checkout.)
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def load_setup():
    spec = importlib.util.spec_from_file_location("nvsbench_setup", ROOT / "setup.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # not __main__: setup() is not called
    return module


def folders_with(pattern: str, roots) -> set[str]:
    """Folders under ``roots`` holding a file matching ``pattern``, as ``nvsbench.a.b``."""
    out = set()
    for root in roots:
        for f in (ROOT / root).rglob(pattern):
            if "__pycache__" not in f.parts:
                rel = f.parent.relative_to(ROOT)
                out.add(".".join(("nvsbench", *rel.parts)))
    return out


def test_every_folder_with_python_files_is_a_package():
    setup = load_setup()
    found = set(setup.packages())
    assert set(setup.ROOTS) == {"bench", "methods", "scenes", "configs"}
    missing = folders_with("*.py", setup.ROOTS) - found
    assert not missing, f"setup.py finds no package for {sorted(missing)}"
    # The one that was once left out of a hand-written list.
    assert "nvsbench.methods.numerics" in found


def test_every_folder_of_configs_ships_its_yaml():
    setup = load_setup()
    found = set(setup.packages())
    with_yaml = folders_with("*.yaml", setup.ROOTS)
    assert {"nvsbench.configs.field", "nvsbench.configs.hydra.launcher"} <= with_yaml
    assert not with_yaml - found, sorted(with_yaml - found)
    tomllib = pytest.importorskip("tomllib")
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "*.yaml" in conf["package-data"]["*"]  # yaml of every package found
    assert "packages" not in conf, "packages are found by setup.py, not listed in pyproject"


def test_packages_map_to_their_folders_and_nothing_else_ships():
    setup = load_setup()
    found = setup.packages()
    assert found == sorted(set(found))
    mapping = setup.package_dir()
    for name in found:
        parts = name.split(".")
        assert parts[0] == "nvsbench" and parts[1] in setup.ROOTS, name
        assert "__pycache__" not in parts and "tests" not in parts, name
        # setuptools resolves a subpackage through its root's entry in package_dir.
        folder = ROOT / mapping[".".join(parts[:2])] / Path(*parts[2:])
        assert folder.is_dir(), f"{name} -> {folder}"
