#!/usr/bin/env bash
# The speed check of a change to the hot paths (docs/design.md §10): `nvs-perf --ab` of the
# working tree against REV on a fixed, small set of cells, every field of the sweep once (the
# grids with the opacity-inversion integrator ours_unbiased, the others with quadrature) and
# gaussians x splat, at one thread, then the cells that got slower.
#
#   scripts/perf_check.sh [REV]   REV: a commit, branch or tag (default: the merge base with main)
#
#   NVS_PERF            the nvs-perf to run (default .venv/bin/nvs-perf)
#   PERF_CHECK_ROUNDS   alternating rounds per cell (default 10)
#   PERF_CHECK_STEPS    training steps per round (default 2)
#
# Exit status: 0 no cell slower; 3 a cell slower than REV beyond its 95 % interval; 1 a cell
# not timed on a side (e.g. REV predates the method); 2 no REV. A benchmark, not a test: it
# prints a table and decides nothing on a shared machine by itself.
set -uo pipefail
cd "$(dirname "$0")/.."
NVS_PERF=${NVS_PERF:-.venv/bin/nvs-perf}
ROUNDS=${PERF_CHECK_ROUNDS:-10}
STEPS=${PERF_CHECK_STEPS:-2}

# field integrator, one cell per line (tests/test_perf_check.py: each names a config, and every
# field of the sweep is here once)
CELLS="
ours_grid ours_unbiased
plenoxels ours_unbiased
dvgo ours_unbiased
nerf quadrature
nerf_sh quadrature
ngp quadrature
nsvf quadrature
gaussians splat
"

rev=${1:-}
if [ -z "$rev" ]; then
  rev=$(git merge-base HEAD main 2>/dev/null || git merge-base HEAD origin/main 2>/dev/null)
fi
if [ -z "$rev" ]; then
  echo "perf_check: no merge base with main or origin/main; give a revision: scripts/perf_check.sh REV" >&2
  exit 2
fi
name=$(git rev-parse --short "$rev" 2>/dev/null || echo "$rev")
echo "perf_check: working tree / $rev ($name), $ROUNDS rounds of $STEPS steps per cell, 1 thread"
t0=$SECONDS
status=0
slower=()
while read -r field integ; do
  [ -n "$field" ] || continue
  out=$("$NVS_PERF" --ab "$rev" --fields "$field" --integrators "$integ" --threads 1 \
    --steps "$STEPS" --repeats "$ROUNDS" 2>&1)
  rc=$?
  # the cell's line (two spaces in front), or nvs-perf's error
  line=$(grep -E "^  $field x $integ " <<<"$out" || tail -n 1 <<<"$out")
  echo "$line"
  [ "$rc" -eq 3 ] && slower+=("$line")
  if [ "$rc" -eq 2 ]; then exit 2; fi
  if [ "$rc" -gt "$status" ]; then status=$rc; fi
done <<<"$CELLS"
echo "perf_check: $((SECONDS - t0)) s"
if [ "${#slower[@]}" -eq 0 ]; then
  echo "perf_check: nothing slower than $name beyond its interval"
else
  echo "perf_check: slower than $name:"
  printf '%s\n' "${slower[@]}"
fi
exit "$status"
