"""The names of the FMUs we ship and the (FMI version, kind) variants built of each.

A module of constants only, so that a study can register the names with the
engine (``cosim.engine.model.plugins.register_fmus``) without importing the build.
"""

from __future__ import annotations

NAMES = ("BeamPlant19", "NominalPlant3", "Disturbance", "BeamPlant2x2", "Sum2", "AdaptiveController",
         "AdaptiveController2x2")
#: (fmi_version, kind) variants built for each name.
VARIANTS = {
    "BeamPlant19": ((2, "cs"), (3, "cs"), (2, "me"), (3, "me")),
    "NominalPlant3": ((2, "cs"), (3, "cs"), (2, "me"), (3, "me")),
    "Disturbance": ((2, "cs"), (3, "cs")),
    "BeamPlant2x2": ((2, "cs"), (3, "cs"), (2, "me"), (3, "me")),
    "Sum2": ((2, "cs"), (3, "cs")),
    "AdaptiveController": ((2, "cs"), (3, "cs")),
    "AdaptiveController2x2": ((2, "cs"), (3, "cs")),
}
