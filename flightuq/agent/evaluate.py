# TEMPORARY shim while the trainer is being edited; removed before commit.
from flightuq.episodes.evaluation import evaluate_policy  # noqa: F401
