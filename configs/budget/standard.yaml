# The quality targets on lego_truck 64x64, 2-core CPU: 25-95 s of training per field with
# quadrature (experiment=standard: 7 cells in 8 min), all 25 test views.
name: standard
steps: null
time_limit_s: null
batch_rays: null       # null: the field's optim.batch_rays
test_views: null     # all test views
