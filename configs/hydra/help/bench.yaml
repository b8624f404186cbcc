# nvs-bench --help (configs/bench.yaml selects it). Hydra's own flags: nvs-bench --hydra-help.
# ${help_groups:...} lists a group's options (bench/config/help.py).
app_name: nvs-bench
header: nvs-bench trains and scores one benchmark cell, or with -m a sweep of cells.
footer: |-
  More: docs/usage.md (cells, budgets, sweeps, launchers, records). Hydra's own flags: --hydra-help.
template: |-
  ${hydra.help.header}

  A cell is scene × field × integrator × budget × seed: the dataset is generated (or reused),
  the field trained, the test views rendered and scored, and one result.json written under
  results_dir/SCENE/. A cell whose record exists is skipped; a failed cell is recorded and a
  sweep goes on.

  Examples:
    nvs-bench scene=lego_truck field=plenoxels integrator=quadrature budget=quick seed=0
    nvs-bench -m field=nerf,plenoxels integrator=quadrature,ours_trapezoid seed=0,1,2  # 12 cells
    nvs-bench -m experiment=quick      # the README's main job, then reports/quick.md

  Config groups (group=option; now: what this command line chooses):
  ${help_groups:scene,field,integrator,budget}

  Sweeps (-m experiment=NAME, configs/experiment/):
  ${help_groups:experiment}

  Keys (key=value):
    seed=N                the cell's seed (default 0; -m seed=0,1,2: three cells)
    results_dir=DIR       records go to DIR/SCENE/CELL/result.json (default results)
    device=cpu|cuda       default auto: cuda when present, else cpu
    threads=N             torch threads (default null: cores / n_jobs)
    rerun=true            rerun a cell whose record exists (the old one moves to history/)
    verbose=true          Hydra's launch lines, third-party INFO logs and every skipped pair
    KEY=VALUE             any key of the composed config, e.g. scene.resolution=32 budget.steps=100

  Flags:
    -m, --multirun        a sweep: one cell per combination of the comma-separated values
    -v, --verbose         the same as verbose=true
    --cfg job             print the composed config (every key, its value) and run nothing;
                          add --resolve to resolve its interpolations
    --info                where each config came from (search path, defaults list)

  ${hydra.help.footer}
