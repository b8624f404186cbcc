# Generated scene (scenes/bricks.py: lego_city), rendered by scenes/render.py; see
# scenes/generate.py. A harder scene than lego_truck: printed textures, parts 1-2 px wide, glossy
# and matte plastics, a glass greenhouse (scenes/detail.py measures its fine detail).
name: lego_city
kind: generated
resolution: 100         # square images, pixels (the thin parts are sized for 100 px)
n_train: 100            # random poses on the upper hemisphere (seeded)
n_val: 10
n_test: 25              # orbit at test_elevation_deg
radius: 3.6             # close enough that the city fills the frame; near corners of the base
                        # plate touch the image border in some views
fov_deg: 40.0           # horizontal field of view
test_elevation_deg: 30.0
min_elevation_deg: 5.0
max_elevation_deg: 85.0
supersample: 2          # render at 2x and area-average premultiplied colour (anti-aliasing)
seed: 0
path: null
downscale: 1
