# Equal wall time: every cell trains for about wall_s seconds with its whole schedule. The step
# count is scaled from the same cell's record at budget `reference` under `calibrate_from`
# (nvsbench.bench.run.wall_time_steps), so run that equal-steps sweep first, on the same machine with
# the same launcher settings (experiment=equal_cost, then experiment=equal_time).
name: equal_time
steps: null
time_limit_s: null
batch_rays: null       # null: the field's optim.batch_rays
test_views: 8
wall_s: 20
reference: quick
calibrate_from: results/equal_cost
