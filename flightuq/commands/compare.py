"""`flightuq compare`: the same episodes on the kinematic and the JSBSim backend, open and closed loop.

Writes `compare.md` and `compare.json` (and, unless --no-record, `compare.rrd` with the tracks side by
side) into the run folder and prints the Markdown report.
"""

from flightuq.commands.options import workflow_command

HELP = "fly the same episodes on both backends and report how they diverge"
register, run = workflow_command("compare", HELP, "CompareOptions", "flightuq.workflows.compare:compare")
