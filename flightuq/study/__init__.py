"""Sweeps of training runs and the paper's study built on them.

grid                 sweep config (TOML) -> the runs it plans, each a TrainConfig
runs                 one run in its folder: state (fresh/partial/done), train or resume
bundle               a run folder as bytes and back (how Ray ships results to the driver)
pool                 --runs-on local: a process pool
remote               --runs-on ray: Ray tasks
progress             the sweep's one progress bar
data                 loading run folders for the findings
field_snapshots      fields from kept checkpoints (old runs)
runaway_flags        the trainer's runaway flag, or its bound applied to an old run's metrics
verdicts             verdict objects and their thresholds
findings             the paper's six findings as pure functions
extended             the extended grid's table
final_flights        final agents flown on both backends
figures              Figures 1-3 as PNG
report               report.md
settings             the [study] table of a study config
study_recording      the study as one Rerun recording
exploration          the exploration study (`flightuq explore`)
exploration_figures  its figures as PNG
"""
