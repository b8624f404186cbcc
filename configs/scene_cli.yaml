# nvs-scene: render a generated scene to a Blender-format dataset.
#   nvs-scene scene=lego_truck out=DIR scene.resolution=128
defaults:
  - scene: lego_truck
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled
  - override hydra/help: scene
  - _self_

out: ???                # output folder (must not exist or be empty, unless overwrite=true)
overwrite: false

hydra:
  output_subdir: null   # no .hydra/ folder
  run:
    dir: .              # nothing is created in the working directory
