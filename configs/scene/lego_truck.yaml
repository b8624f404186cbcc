# Generated scene (scenes/bricks.py), rendered by scenes/render.py; see scenes/generate.py.
name: lego_truck
kind: generated
resolution: 64          # square images, pixels
n_train: 100            # random poses on the upper hemisphere (seeded)
n_val: 10
n_test: 25              # orbit at test_elevation_deg
radius: 3.2             # camera distance from the origin; the object fits in [-1, 1]^3
fov_deg: 40.0           # horizontal field of view
test_elevation_deg: 30.0
min_elevation_deg: 5.0
max_elevation_deg: 85.0
supersample: 2          # render at 2x and area-average premultiplied colour (anti-aliasing)
seed: 0
path: null
downscale: 1
# The dataset digest this config generates, keyed by the dataset's config hash (the cache
# folder's suffix: every field that changes the files, and the generator version), so an
# override (scene.resolution=32) or a new generator version expects nothing. The digest is
# files_sha256, sha256 over the files' hashes in nvs_meta.json; generator version 4 rounds the
# poses, one generation on every CPU (reports made before it name older digests). nvs-scene
# and nvs-bench say so in one line when this machine generates another (docs/usage.md:
# datasets across machines). Not part of the cache key or of any cell's identity.
expected_digest:
  "4eec138aec7b": 701980f6787a2bbec2d9908715eebf61b749a58732009bf2d045683cc57a4665
