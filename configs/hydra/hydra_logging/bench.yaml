# Hydra's own logging in nvs-bench (configs/bench.yaml selects it): its timestamped launch lines
# ("Launching 3 jobs locally", "#0 : field=..." per job) show with verbose=true (or -v) only;
# warnings and errors always. hydra.verbose=true still turns on Hydra's DEBUG lines.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][HYDRA] %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
root:
  level: ${log_level:${verbose}}
  handlers: [console]
disable_existing_loggers: false
