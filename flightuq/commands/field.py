"""`flightuq field RUN`: a run's uncertainty field (mean over headings) as .npz, PNG heatmap and recording."""

from flightuq.commands.options import workflow_command

HELP = "a run's heading-averaged uncertainty field: .npz, PNG heatmap, recording"
register, run = workflow_command("field", HELP, "FieldOptions", "flightuq.workflows.field:field_command")
