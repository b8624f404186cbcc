# CI: seconds a cell. Step counts are the field's `steps.smoke`. Not tuned for quality: sized so
# every field x integrator cell runs in seconds (lego_brick and lego_city at 16 px in CI).
name: smoke
steps: null          # null: the field's own step count for this budget
time_limit_s: null
batch_rays: 256       # null: the field's optim.batch_rays
test_views: 2
