# nvs-scene --help (configs/scene_cli.yaml selects it). Hydra's own flags: nvs-scene --hydra-help.
app_name: nvs-scene
header: nvs-scene renders a generated scene into a Blender-format dataset folder.
footer: |-
  Hydra's own flags: --hydra-help.
template: |-
  ${hydra.help.header}

  Writes transforms_{train,val,test}.json, RGBA PNGs, depth maps and the mesh into out=DIR
  (which must be new or empty, unless overwrite=true); nothing else is written.

  Examples:
    nvs-scene scene=lego_truck out=DIR                 # 64x64, 100 train / 10 val / 25 test
    nvs-scene scene=lego_glass out=DIR scene.resolution=128 overwrite=true

  Config group (group=option):
  ${help_groups:scene}
              (scene=blender reads a dataset from disk: nvs-bench only)

  Keys (key=value):
    out=DIR          the output folder (required)
    overwrite=true   write into a folder that is not empty
    scene.KEY=VALUE  any key of the scene, e.g. scene.resolution=128 scene.n_train=50

  Flags:
    --cfg job        print the composed config (every key and its value) and render nothing

  ${hydra.help.footer}
