# The README's main job: the whole matrix on lego_truck 64x64 (42 cells) within 30 minutes on
# 2 cores; measured 10 min (2 torch threads, sequential launcher). Tuned on: lego_truck 64x64
# only (each field's steps.quick).
name: quick
steps: null
time_limit_s: null
batch_rays: null       # null: the field's optim.batch_rays
test_views: 8
