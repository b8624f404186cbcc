# The quality targets on lego_truck 64x64, 2-core CPU: 25-95 s of training per field with
# quadrature, all 25 test views. Tuned on: lego_truck 64x64 only (each field's steps.standard).
# On lego_city 100x100 (not tuned there) dvgo scored 28.00 dB with quadrature; the cells take
# longer there (bigger images, more occupied voxels).
name: standard
steps: null
time_limit_s: null
batch_rays: null       # null: the field's optim.batch_rays
test_views: null     # all test views
