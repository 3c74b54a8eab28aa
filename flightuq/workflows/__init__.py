"""What the commands do, as functions of an options dataclass: fly, evaluate, compare, demo.

Commands parse arguments into these options and call the workflow; Python users call them directly.
"""
