"""The package layout for setuptools; everything else is in pyproject.toml.

The folders stay at the top level but install under one namespace, ``nvsbench.*`` (no generic
top-level module such as ``bench`` is ever installed or shadowed by a user's folder). Every
folder below them is found, not listed: a new subpackage, or a new folder of configs, ships in
the wheel with no edit here (``tests/test_packaging.py`` checks it).
"""

from pathlib import Path

from setuptools import find_namespace_packages, setup

HERE = Path(__file__).resolve().parent
# The top-level folders, each installed as nvsbench.<folder>.
ROOTS = ("bench", "methods", "scenes", "configs")


def packages() -> list[str]:
    """``nvsbench.<folder>`` for every folder under :data:`ROOTS`, sorted: namespace folders
    (``configs/field``, no ``__init__.py``) included, as they carry package data;
    ``__pycache__`` left out."""
    found = find_namespace_packages(
        where=str(HERE), include=[*ROOTS, *(f"{r}.*" for r in ROOTS)], exclude=["*__pycache__*"]
    )
    return sorted(f"nvsbench.{p}" for p in found)


def package_dir() -> dict[str, str]:
    """``nvsbench.<root>`` -> ``<root>``; setuptools maps the subpackages below each."""
    return {f"nvsbench.{r}": r for r in ROOTS}


if __name__ == "__main__":
    setup(packages=packages(), package_dir=package_dir())
