"""The jitter study's registration with the engine (entry point ``cosim.plugins: jitter``).

It adds the controller blocks (``cosim.study.controllers``) and the
``[identify]`` table: before a run, the plant is identified
(``cosim.study.identify.identify_for_scenario``) and controllers with
``G0 = "identified"`` use the result; ``validate`` checks them against the
nominal ``NominalPlant3`` instead, since the model exists only after the run's
identification.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cosim.engine.errors import UserError
from cosim.engine.model import plugins
from cosim.engine.model.suggest import did_you_mean
from cosim.fmus.names import NAMES as FMU_NAMES

#: what a run of the study's scenarios imports: fork servers import it once (sweeps, cosim paper)
RUN_STACK = (
    "numpy",
    "pyarrow.parquet",
    "fmpy",
    "cosim.controller.adaptive",
    "cosim.engine.run",
    "cosim.study.plugin",
    "cosim.study.controllers",
)

#: block kind -> (factory, signature), by import path: resolved when a scenario uses the kind, so
#: registering (in every process that parses a scenario) imports none of the controllers' libraries
BLOCKS = {
    "AdaptiveController": ("cosim.study.controllers:make_adaptive",
                           "cosim.controller.adaptive:AdaptiveController"),
    "FixedController": ("cosim.study.controllers:make_fixed", "cosim.controller.design:FixedController"),
    "CoupledAdaptiveController": ("cosim.study.mimo_block:make_coupled_controller",
                                  "cosim.study.mimo_block:scenario_parameters"),
}


def check_identify(d: dict[str, Any], source: str) -> None:
    """Static checks of an ``[identify]`` table at parse time."""
    ident = d["identify"]
    comps = d.get("components", {})
    for key in ("plant", "input", "output"):
        if key in ident and not isinstance(ident[key], str):
            raise UserError(f"{source}: [identify] key {key!r}: must be a string, got {ident[key]!r}.")
    if "plant" in ident and ident["plant"] not in comps:
        raise UserError(
            f"{source}: [identify] key 'plant': no component {ident['plant']!r}"
            f"{did_you_mean(ident['plant'], comps)}"
        )


def prepare_identify(scenario: Any, run_dir: Path) -> dict[str, Any]:
    """Identify the plant into ``run_dir/identify``; the model is the context's ``identified``."""
    from cosim.study.identify import identify_for_scenario  # scipy fits: only when a scenario asks

    # absolute: the run folder is relative to where the user runs the command, but a model path in
    # G0 is resolved against the scenario's folder (an input names files relative to its own file)
    model = Path(identify_for_scenario(scenario, run_dir)).resolve()
    return {"identified": model, "run_json": {"identified_model": str(model)}}


def identify_for_validation(scenario: Any) -> Any:
    """The scenario ``validate`` checks: ``G0 = "identified"`` replaced by the nominal model."""
    if not any(c.get("parameters", {}).get("G0") == "identified" for c in scenario.components.values()):
        return scenario
    for name, c in list(scenario.components.items()):
        if c.get("parameters", {}).get("G0") == "identified":
            scenario = scenario.set(f"{name}.G0", "NominalPlant3")
    return scenario


def register() -> None:
    """Called once per process by ``cosim.engine.model.plugins.load``."""
    for kind, (factory, signature) in BLOCKS.items():
        plugins.register_block(kind, factory, signature=signature)
    plugins.register_fmus(FMU_NAMES, "cosim.fmus.build:fmu_path")
    plugins.register_fmu_form("AdaptiveController", "cosim.study.controllers:adaptive_fmu_form")
    # fmu = "AdaptiveController" takes G0 = "<model JSON>" or a plant name, as the block does
    plugins.register_fmu_parameters("AdaptiveController", ("G0",),
                                    "cosim.study.controllers:adaptive_fmu_parameters")
    plugins.register_table(
        "identify", check=check_identify, prepare=prepare_identify, for_validation=identify_for_validation
    )
