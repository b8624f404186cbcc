#!/usr/bin/env bash
# The wheel a user gets from `pip install .` or an index installs and runs: build it from the
# checkout's files (tracked, plus untracked ones git does not ignore), install it into a fresh
# virtual environment outside the checkout, then, from a folder that is not the repository,
# import every package, list the sweep of every field, run two smoke cells of a grid field and
# write their report with nvs-report.
#
# The fresh environment borrows the dependencies (torch, hydra, ...) from .venv through a .pth
# line instead of installing them again; .pth files there (the editable install's finder) are not
# read, so only the wheel provides nvsbench.
#
#   PY   the Python whose pip builds the wheel and whose site-packages lends the dependencies
#        (default .venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
PY=${PY:-$repo/.venv/bin/python}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
t0=$SECONDS

# 1. The wheel, built from a copy of the checkout's files (no stale build/ folder, nothing
#    ignored by git, such as .venv or results, can leak into it).
mkdir -p "$work/src" "$work/dist" "$work/run"
git ls-files -z --cached --others --exclude-standard \
  | tar -C "$repo" --null -T - --ignore-failed-read -cf - 2>/dev/null | tar -C "$work/src" -xf -
"$PY" -m pip wheel -q --no-deps "$work/src" -w "$work/dist"
wheel=$(ls "$work/dist"/nvsbench-*.whl)
echo "wheel-check: built $(basename "$wheel") ($((SECONDS - t0)) s)"

# 2. A fresh environment outside the checkout, the wheel its only nvsbench.
venv="$work/venv"
"$PY" -m venv --without-pip "$venv"
site=$("$venv/bin/python" -c "import sysconfig; print(sysconfig.get_path('purelib'))")
deps=$("$PY" -c "import sysconfig; print(sysconfig.get_path('purelib'))")
echo "$deps" >"$site/_nvsbench_wheel_check_deps.pth"
"$PY" -m pip --python "$venv/bin/python" install -q --no-deps --no-index "$wheel"

# 3. From a folder that is not the repository.
cd "$work/run"
"$venv/bin/python" - "$venv" "$repo" <<'EOF'
import importlib
import importlib.util
import pkgutil
import sys
from pathlib import Path

venv, repo = (Path(p).resolve() for p in sys.argv[1:])
import nvsbench

for entry in nvsbench.__path__:
    if not Path(entry).resolve().is_relative_to(venv):
        sys.exit(f"wheel-check: nvsbench found outside the fresh environment: {entry}")
for top in ("bench", "methods", "scenes"):
    if importlib.util.find_spec(top) is not None:
        sys.exit(f"wheel-check: a top-level {top!r} module is importable")
names = [m.name for m in pkgutil.walk_packages(nvsbench.__path__, "nvsbench.")]
for need in ("nvsbench.methods.numerics", "nvsbench.methods.fields.ours_grid", "nvsbench.configs"):
    if need not in names:
        sys.exit(f"wheel-check: the wheel has no {need}")
for name in names:
    if ".peers." in name:  # scripts run by another environment's Python
        continue
    try:
        mod = importlib.import_module(name)
    except ImportError as e:
        sys.exit(f"wheel-check: {name} does not import from the wheel: {e}")
    where = Path(mod.__file__ or next(iter(mod.__path__))).resolve()
    if not where.is_relative_to(venv) or where.is_relative_to(repo):
        sys.exit(f"wheel-check: {name} imported from {where}, not from the wheel")
print(f"wheel-check: {len(names)} packages and modules import from the wheel")
EOF

# The configs shipped in the wheel give the same sweep of every field as the checkout's.
want=$("$PY" -c "from nvsbench.bench.config import catalog; print(catalog.sweep('field'))")
got=$("$venv/bin/nvs-bench" experiment=smoke --cfg hydra --resolve -p hydra.sweeper.params \
  | sed -n 's/^field: //p')
if [ "$got" != "$want" ]; then
  echo "wheel-check: the wheel's smoke sweep has fields '$got', the checkout's '$want'" >&2
  exit 1
fi

# Two smoke cells of a grid field (its exact optical depth lives in nvsbench.methods.numerics)
# on a tiny scene, then their report.
"$venv/bin/nvs-bench" -m experiment=smoke field=ours_grid integrator=quadrature,ours_mis \
  results_dir="$work/run/results" cache_dir="$work/run/cache" threads=1 progress=false
"$venv/bin/nvs-report" "$work/run/results" -o "$work/run/smoke.md" --strict --expect-cells 2
echo "wheel-check: ok ($((SECONDS - t0)) s)"
