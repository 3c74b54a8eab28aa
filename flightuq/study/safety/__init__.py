"""The safety study (`flightuq safety`, docs/safety.md): trained agents flown on paired starts by the policy
alone, the baseline, the monitor and its random-switching controls, over distribution shifts.

design     the [study] table of a safety config: shifts, arms, episodes (checked, one-line errors)
shifts     a shift's scenario: a bundled scenario changed by scenario keys
flying     `fly_arm`: one (agent, shift, arm)'s episodes, as per-episode rows
cells      one file per (agent, shift, arm): written atomically, skipped when present
jobs       what is left to fly, flown locally or on Ray
measures   rates, paired differences, costs, AUROC, risk-coverage, calibration from the cells
verdicts   the verdict rules, pure functions with named thresholds
report     report.md and safety.json;  figures  the PNGs;  recording  the representative pairs
"""
