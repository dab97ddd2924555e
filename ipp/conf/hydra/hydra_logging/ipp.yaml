# Hydra's own log (the launcher's per-job listing, "#12 : trial=4 planner=ipp ..."): into <sweep dir>/hydra.log,
# not on the console, where ipp.sweep prints one live progress line instead. Warnings still reach the console.
version: 1
formatters:
  simple:
    format: "[%(asctime)s][HYDRA] %(message)s"
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
    level: WARNING
  file:
    class: ipp.progress.SweepLog   # a FileHandler that makes the sweep folder on its first record
    formatter: simple
    filename: ${hydra.sweep.dir}/hydra.log
root:
  level: INFO
  handlers: [console, file]
disable_existing_loggers: false
