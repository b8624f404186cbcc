# Kept beside the anytime curves (nvs-report --at-time): a curve point at T s is a run part-way
# through a schedule sized for its step budget (learning rate still high, grids not yet
# upsampled or pruned), so it understates what a method reaches when its whole schedule fits in
# T s. --at-time answers "how good after T s of this run" from any one sweep; this budget answers
# "how good with a schedule that ends at T s", at the cost of a calibration sweep.
#
# Equal wall time: every cell trains for about wall_s seconds with its whole schedule. The step
# count is scaled from the same cell's record at budget `reference` under `calibrate_from`
# (nvsbench.bench.cell.budget.wall_time_steps), so run that equal-steps sweep first, on the same
# machine with the same launcher settings (experiment=equal_cost, then experiment=equal_time).
name: equal_time
steps: null
time_limit_s: null
batch_rays: null       # null: the field's optim.batch_rays
test_views: 8
wall_s: 20
reference: quick
calibrate_from: results/equal_cost
# Idle seconds per reference unit: the reference workload's wall ms on an idle machine at
# idle_reference_threads torch threads (nvs-perf --reference). 7.0 ms at one thread is this
# project's machine (2-core x86_64, AVX-512 kernels; docs/design.md §11), so wall_s means idle
# seconds there and the step counts follow the reference record's units alone. null takes the
# calibration records' median reference CPU time (one thread only), which moves with the load
# those records ran under.
idle_reference_ms: 7.0
idle_reference_threads: 1
