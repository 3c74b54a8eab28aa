"""`flightuq fly`: fly episodes with a controller on either backend, print the outcomes, record them."""

from flightuq.commands.options import workflow_command

HELP = "fly episodes with a controller, print outcomes, record them"
register, run = workflow_command("fly", HELP, "FlyOptions", "flightuq.workflows.fly:fly")
