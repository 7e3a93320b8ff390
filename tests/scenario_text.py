"""TOML text shared by the tests' scenario files."""

#: the paper's loop (Fig. 1): ctrl.u drives the plant, the controller sees y + d through the Sum ``meas``
LOOP_CONNECTIONS = """
[[connections]]
from = "ctrl.u"
to = "plant.u"
[[connections]]
from = "plant.y"
to = "meas.in1"
[[connections]]
from = "dist.d"
to = "meas.in2"
[[connections]]
from = "meas.out"
to = "ctrl.y"
"""
