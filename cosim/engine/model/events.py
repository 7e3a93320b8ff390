"""The manipulator: what changes in a running system at time t (the scenario's ``[[events]]``).

As in libcosim's algorithm / observer / manipulator split, the master loop
(``cosim.engine.run``) owns time and stops at each event's step, the recorder
observes, and this module changes things: ``set`` a parameter or variable
(FMU variables through FMI, block parameters through the block's settable
protocol), or ``freeze`` / ``unfreeze`` / ``enable`` / ``disable`` a block.
"""

from __future__ import annotations

from typing import Any

from cosim.engine.errors import SimulationError
from cosim.engine.fmi.fmu import FMUComponent
from cosim.engine.model.blocks import set_parameter
from cosim.engine.model.scenario import split_ref
from cosim.engine.model.system import System


def schedule(events: list[dict[str, Any]], t0: float, h: float) -> dict[int, list[dict[str, Any]]]:
    """The events by the communication step at which they apply, in file order within a step."""
    out: dict[int, list[dict[str, Any]]] = {}
    for ev in events:
        out.setdefault(int(round((ev["time"] - t0) / h)), []).append(ev)
    return out


def apply(system: System, ev: dict[str, Any]) -> None:
    """Carry out one event on the running system; a failure is a ``SimulationError`` naming it."""
    if ev["action"] == "set":
        cname, var = split_ref(ev["target"], system.components)
        c = system.components[cname]
        if isinstance(c, FMUComponent):
            try:
                c.set_value(var, ev["value"])
            except Exception as exc:
                raise SimulationError(
                    f"event at t = {ev['time']}: setting {ev['target']} = {ev['value']!r} "
                    f"failed ({exc}){c.last_log()}"
                ) from None
        else:
            try:
                set_parameter(c, var, ev["value"])
            except Exception as exc:
                raise SimulationError(
                    f"event at t = {ev['time']}: setting {ev['target']} = {ev['value']!r} failed: {exc}"
                ) from None
    else:
        getattr(system.components[ev["target"]], ev["action"])()
