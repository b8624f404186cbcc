"""Nothing committed is written over by default: which of the files a command would write are
tracked by git, and the one-line refusal that names ``--overwrite``.

A path is tracked when ``git ls-files --error-unmatch`` run in its folder's repository knows it
(a folder: when it holds a tracked file). Without git, outside a repository, or for a path that
does not exist yet, nothing is tracked: the check fails soft and never blocks a write.
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterable
from pathlib import Path

from nvsbench.bench.config.rules import ConfigError


def tracked(path: Path) -> bool:
    """Whether ``path`` (an existing file, or a folder holding files) is tracked by git."""
    path = Path(path)
    if not path.exists():
        return False
    where = path if path.is_dir() else path.parent
    try:
        r = subprocess.run(
            ["git", "ls-files", "--error-unmatch", "--", path.name if path.is_file() else "."],
            cwd=where,
            capture_output=True,
            timeout=30,
        )
    except (OSError, subprocess.SubprocessError):  # no git, or it hung
        return False
    return r.returncode == 0


def tracked_paths(paths: Iterable[Path]) -> list[Path]:
    """The given paths that git tracks."""
    return [Path(p) for p in paths if tracked(Path(p))]


def check_overwrite(
    key: str, paths: Iterable[Path], overwrite: bool, flag="--overwrite", elsewhere="-o"
) -> None:
    """:class:`ConfigError` (one line, naming ``flag`` and ``elsewhere``, the option that
    writes elsewhere) when a path is tracked and ``overwrite`` is off."""
    if overwrite:
        return
    hit = tracked_paths(paths)
    if hit:
        raise ConfigError(
            key,
            hit[0],
            f"tracked by git, would be written over: add {flag} to replace it "
            f"(or write elsewhere with {elsewhere})",
        )
