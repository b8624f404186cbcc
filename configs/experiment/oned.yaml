# @package _global_
# The 1D integrator study (fog / wall / glass) through nvs-bench; same as `nvs-oned`.
# Regenerate the committed reports/oned.md: nvs-bench experiment=oned oned_out=reports
# oned_overwrite=true.
task: oned
oned_out: results/oned
oned_overwrite: false
