"""Not benchmarks: code the benchmarks import, and scripts they run as child processes.

Imported: `common` (paths, machine, JSON output, measured child runs), `xfoil` (the XFOIL
set-up of `panel` and `plants`), `learner_timing` and `sample_efficiency` (parts of
`learning`). Child processes, `python -m bench.helpers.<name>` with cwd experiments/:
`panel_table` (one cold c_l table, for `panel`) and `run_profile` (a profiled run, for `run`).
"""
