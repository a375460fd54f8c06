# multires_q: the paper's numerical example by default.
# Schema: multires_q.config.Config (registered as base_config) -> typos and wrong types fail at start-up.
defaults:
  - base_config
  - airfoil: naca_thickness_camber
  - panel: default
  - discretization: paper
  - agent: paper
  - evaluation: paper
  - launcher: basic
  - experiment: paper
  - _self_

hydra:
  callbacks:
    aggregate:
      _target_: multires_q.aggregate.AggregateCallback
  run:
    dir: outputs/${name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        # Keys that never change a result (or are paths) stay out of job directory names.
        exclude_keys: [progress, hydra.verbose, panel.cache_dir, panel.use_cache, compile_cache_dir,
                       resume, +sweep, sweep, launcher]
