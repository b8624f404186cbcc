# The quality targets: each field's steps.standard (per-field step counts), all 25 test views.
# Tuned on lego_truck 64x64 (the step counts) and checked on lego_city 100x100, where Plenoxels'
# upsampling schedule was retuned on both scenes. Measured (experiment=standard, quadrature,
# 3 seeds, 1 thread per cell, two cells at a time on a 2-core CPU): PSNR lego_truck 29.1-33.7
# dB, lego_city 23.6-29.8 dB, 80-600 s of training per cell; every field's curve still gained
# 2-6 dB on held-out pixels over the second half of its steps on both scenes (the report's
# "still improving" table), so rankings here are rankings at this budget, not at convergence.
name: standard
steps: null
time_limit_s: null
batch_rays: null       # null: the field's optim.batch_rays
test_views: null     # all test views
