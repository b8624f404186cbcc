# nvs-oned --help (configs/oned.yaml selects it). Hydra's own flags: nvs-oned --hydra-help.
app_name: nvs-oned
header: nvs-oned runs the 1D integrator study on fog / wall / glass and writes its report.
footer: |-
  More: reports/oned.md (the committed study). Hydra's own flags: --hydra-help.
template: |-
  ${hydra.help.header}

  Each estimator's error (and its gradient's) against the exact integral of a density profile
  along one ray, by the number of colour samples per ray: out/oned.csv, out/oned.md and figures.

  Examples:
    nvs-oned                                   # results/oned/oned.md, oned.csv, figures
    nvs-oned out=reports overwrite=true        # the committed reports/oned.*
    nvs-oned out=DIR n_values=[8,32] seeds=5   # a quicker run

  Profiles (scenes=[a,b,...], configs/volume1d/):
  ${help_groups:volume1d}

  Keys (key=value; now):
    out=${out}  seeds=${seeds}  base_seed=${base_seed}  figure_n=${figure_n}
    n_values=[...]   colour-evaluation budgets N per ray
    estimators.NAME  the estimators compared (--cfg job lists them)

  Flags:
    --cfg job        print the composed config (every key and its value) and run nothing

  ${hydra.help.footer}
