# nvs-bench's job logging (configs/bench.yaml selects it): the console and each job's run.log
# show warnings and errors only, so third-party INFO lines (PyOpenGL's "No OpenGL_accelerate
# module loaded", ...) stay off; verbose=true (or -v) shows INFO. The harness's own loggers
# (nvsbench.*) stay at INFO; its per-cell lines are prints and always show.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
  file:
    class: logging.FileHandler
    formatter: simple
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
root:
  level: ${log_level:${verbose}}
  handlers: [console, file]
loggers:
  nvsbench:
    level: INFO
disable_existing_loggers: false
