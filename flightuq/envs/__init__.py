"""Gymnasium environments of flightuq (registered on `import flightuq`)."""
