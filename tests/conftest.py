"""Test-session settings."""

import os

# Recorders log in-process unless a test asks for a child process (offload=True): the default ("auto")
# decides by the machine's load, which would make which code path a test runs depend on what else runs.
os.environ.setdefault("FLIGHTUQ_RECORDER_PROCESS", "off")
