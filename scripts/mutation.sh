#!/usr/bin/env bash
# Mutation testing of the modules every reported number rests on (not run in CI: minutes to
# tens of minutes). See docs/mutation.md for how to read the output and the known survivors.
#
#   scripts/mutation.sh                          # every module below
#   scripts/mutation.sh bench/stats/verdicts.py        # only the listed module(s)
#   MAX=40 scripts/mutation.sh                   # at most 40 mutants per module (a fixed sample)
#   LINES=300-420 scripts/mutation.sh methods/fields/grid_optical_depth.py
#   LIST=1 scripts/mutation.sh                   # list the mutants, run nothing
#   OUT=m.json scripts/mutation.sh               # also write every outcome to m.json
#   RERUN=m.json scripts/mutation.sh             # only the survivors in m.json (after new tests)
#
# The module list: one line per module, "FILE :: the pytest arguments that cover it". Edit it
# when a module moves or splits (point each new file at the tests that exercise it).
set -euo pipefail
cd "$(dirname "$0")/.."

TARGETS=(
  "bench/stats/metrics.py :: tests/test_metrics.py"
  "methods/integrators/compositing.py :: tests/test_integrators_analytic.py tests/test_integrators_functions.py -k 'analytic or compositing or midpoint or docstring or accumulate or stratified_bins'"
  "methods/integrators/estimators.py :: tests/test_integrators_analytic.py tests/test_integrators_functions.py -k 'analytic or estimators or docstring or fractions'"
  "methods/integrators/inversion.py :: tests/test_integrators_analytic.py tests/test_integrators_functions.py -k 'analytic or levels_to_tau or ift or opaque or docstring or regularised'"
  "methods/integrators/opacity_inversion.py :: tests/test_integrators_functions.py tests/test_integrators_empty_intervals.py tests/test_integrators_render.py::test_spline_knots_are_stratified_in_their_cells_and_fixed_at_test_time tests/test_integrators_render.py::test_refined_knots_sit_at_opacity_strata_of_the_first_spline tests/test_integrators_render.py::test_refined_spline_counts_and_is_closer_to_the_exact_colour tests/test_ours_mis.py"
  "methods/integrators/opacity_sources.py :: tests/test_integrators_functions.py tests/test_integrators_empty_intervals.py tests/test_integrators_render.py::test_spline_knots_are_stratified_in_their_cells_and_fixed_at_test_time tests/test_integrators_render.py::test_refined_knots_sit_at_opacity_strata_of_the_first_spline tests/test_integrators_render.py::test_refined_spline_counts_and_is_closer_to_the_exact_colour tests/test_ours_mis.py"
  "methods/fields/grid_optical_depth.py :: tests/test_grid_optical_depth.py"
  "methods/fields/grid_segments.py :: tests/test_grid_optical_depth.py"
  "methods/fields/grid_cubics.py :: tests/test_grid_optical_depth.py"
  "methods/numerics/numpy_route.py :: tests/test_grid_optical_depth.py"
  "methods/numerics/newton.py :: tests/test_grid_optical_depth.py tests/test_fourier_bilinear.py"
  "bench/stats/verdicts.py :: tests/test_verdicts.py -k 'not report'"
  "bench/stats/published.py :: tests/test_published.py tests/test_nerf_synthetic.py -k 'test_published or kendall or rank_agreement or cites or reads_the_published or refused or no_suite'"
  "bench/records/results.py :: tests/test_results.py"
  "bench/records/claims.py :: tests/test_claims.py -k 'not two_processes'"
)

PY="${PYTHON:-.venv/bin/python}"
[ -x "$PY" ] || PY=python
args=()
for t in "${TARGETS[@]}"; do
  file="${t%% ::*}"
  if [ $# -eq 0 ] || printf '%s\n' "$@" | grep -qxF "$file"; then
    args+=(--target "$t")
  fi
done
if [ ${#args[@]} -eq 0 ]; then
  echo "mutation.sh: none of '$*' is in the module list (scripts/mutation.sh TARGETS)" >&2
  exit 2
fi
[ -n "${MAX:-}" ] && args+=(--max "$MAX")
[ -n "${LINES:-}" ] && args+=(--lines "$LINES")
[ -n "${LIST:-}" ] && args+=(--list)
[ -n "${OUT:-}" ] && args+=(--out "$OUT")
[ -n "${RERUN:-}" ] && args+=(--rerun "$RERUN")
exec "$PY" scripts/mutation.py "${args[@]}"
