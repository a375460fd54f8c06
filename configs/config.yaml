# multires_q -- the paper's numerical example by default.
# Every setting and its default is a field of multires_q.settings.schema.Config (registered as
# base_config), so typos and wrong types fail at start-up; docs/configuration.md lists them all.
# The groups below are the real choices; any setting is an override by its dotted name.
defaults:
  - base_config
  - plant: panel
  - launcher: basic
  - tracker: none
  - experiment: paper
  - _self_

hydra:
  callbacks:
    output_dir:  # hydra.run.dir / hydra.sweep.dir checked before Hydra creates them
      _target_: multires_q.experiment.cli.OutputDirCheck
    aggregate:
      _target_: multires_q.reporting.aggregate.AggregateCallback
    progress:  # a line per finished job of a multirun: k/n done, composite success, time left
      _target_: multires_q.reporting.sweep_progress.SweepProgressCallback
    tracker:  # tracker=mlflow|tensorboard: each finished job's numbers, figures and summary
      _target_: multires_q.reporting.tracker.TrackerCallback
  job_logging:
    loggers:
      jax:  # backend probing ("Unable to initialize backend 'tpu'") is INFO noise; warnings show
        level: WARNING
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
        exclude_keys: [progress, figures, hydra.verbose, panel.cache_dir, panel.use_cache, compile_cache_dir,
                       resume, +sweep, sweep, launcher, limits.max_states_per_level,
                       limits.max_memory_gib, limits.memory_fraction, tracker, tracker.kind,
                       tracker.uri, tracker.experiment]
