"""The files of a training run folder, by name: here, outside `flightuq.agent`, so that deployment and study code
can name them without importing torch."""

MODEL_FILE = "model.safetensors"
BUFFER_FILE = "buffer.npz"
RUNAWAY_FILE = "runaway.json"
