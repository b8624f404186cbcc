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
# The dataset digest this config generates, keyed by the dataset's config hash (the cache
# folder's suffix: every field that changes the files, and the generator version), so an
# override (scene.resolution=32) or a new generator version expects nothing. The digest is
# files_sha256, sha256 over the files' hashes in nvs_meta.json; generator version 4 rounds the
# poses, one generation on every CPU (reports made before it name older digests). nvs-scene
# and nvs-bench say so in one line when this machine generates another (docs/usage.md:
# datasets across machines). Not part of the cache key or of any cell's identity.
expected_digest:
  "b1f274d7778a": aa4e8dccfab40a042b5d94b0f8269482af30587215e2dca00c8e80ccacd435c9
