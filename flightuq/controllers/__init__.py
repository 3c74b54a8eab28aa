"""Controllers: the `Controller` protocol, the built-in baseline and hold-heading, a trained run's policy,
and `load_controller`, the one way commands get one."""

from flightuq.controllers.base import Controller, HoldHeading, StatelessController
from flightuq.controllers.baseline import BaselineController
from flightuq.controllers.loading import BUILT_IN, load_controller

__all__ = [
    "BUILT_IN",
    "BaselineController",
    "Controller",
    "HoldHeading",
    "StatelessController",
    "load_controller",
]
