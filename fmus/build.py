"""The FMUs we ship, where they are built, and building them on demand.

``fmu_path(name, fmi_version, kind)`` is what the rest of the project calls:
it returns the archive in ``fmus/_build/fmi<v>_<kind>/<name>.fmu`` and
(re)builds it first when missing or stale (content hash of the C sources,
the generator and the plant definitions in ``fmus/plants.py``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from . import package
from .controller2x2_fmu import controller2x2_spec
from .controller_fmu import controller_spec
from .disturbance import disturbance_spec
from .lti import MixingParameter, lti_spec
from .names import NAMES, VARIANTS
from .package import FmuSpec
from .plants import AXES, COUPLING, COUPLING_PATTERN, MIMO_PLANTS, PLANTS
from .sum import sum_spec

BUILD_DIR = package.BUILD_ROOT

_PLANT_DESCRIPTIONS = {
    "BeamPlant19": ("Full-order beam-steering plant G(s) = G0 P4 M1..M6 of eq. (1), order 19, "
                    "as a cascade of sections"),
    "NominalPlant3": "Nominal plant model G0(s) of eq. (20), order 3",
    "BeamPlant2x2": ("Two-axis (tip/tilt) beam-steering plant y = diag(G_x, G_y) [[1, c], [c, 1]] u: "
                     "each axis BeamPlant19 (y-axis modes 3 % higher), input cross-coupling c, order 38"),
}
#: the coupling c of BeamPlant2x2: a fixed parameter, set like any start value before initialization
_COUPLING = MixingParameter("c", COUPLING_PATTERN, COUPLING, "input cross-coupling of the axes: "
                            "u_eff = [[1, c], [c, 1]] u (mirror geometry and actuator crosstalk)")


@functools.cache
def spec(name: str, fmi_version: int = 2, kind: str = "cs") -> FmuSpec:
    """The build specification of one of our FMUs (made once per process: do not modify it).

    Made from the plant definitions, which do not change while a process runs; making it
    (realizations, state nominals) costs more than checking that the built FMU is current,
    which every run naming a built-in FMU does.
    """
    if name not in VARIANTS:
        raise ValueError(f"unknown FMU {name!r}: choose one of {', '.join(NAMES)}")
    if (fmi_version, kind) not in VARIANTS[name]:
        have = ", ".join(f"fmi_version={v}, kind={k!r}" for v, k in VARIANTS[name])
        raise ValueError(f"{name} is not built for fmi_version={fmi_version!r}, kind={kind!r} "
                         f"(available: {have})")
    if name == "Disturbance":
        return disturbance_spec(fmi_version)
    if name == "AdaptiveController":
        return controller_spec(fmi_version)
    if name == "AdaptiveController2x2":
        return controller2x2_spec(fmi_version)
    if name in MIMO_PLANTS:
        return lti_spec(MIMO_PLANTS[name](), name, fmi_version, kind, description=_PLANT_DESCRIPTIONS[name],
                        inputs=[f"u_{a}" for a in AXES], outputs=[f"y_{a}" for a in AXES],
                        input_description=[f"actuator command of the {a} axis" for a in AXES],
                        output_description=[f"beam position of the {a} axis" for a in AXES],
                        mixing=[_COUPLING])
    if name == "Sum2":
        return sum_spec(fmi_version)
    return lti_spec(PLANTS[name](), name, fmi_version, kind, description=_PLANT_DESCRIPTIONS[name])


def target_path(name: str, fmi_version: int = 2, kind: str = "cs") -> Path:
    return BUILD_DIR / f"fmi{fmi_version}_{kind}" / f"{name}.fmu"


def fmu_path(name: str, fmi_version: int = 2, kind: str = "cs") -> Path:
    """Path of a built FMU, building it on demand when missing or stale.

    Parameters
    ----------
    name
        ``BeamPlant19``, ``NominalPlant3``, ``Disturbance`` or ``BeamPlant2x2``.
    fmi_version
        2 or 3.
    kind
        ``"cs"`` (Co-Simulation) or ``"me"`` (Model Exchange, plants only).
    """
    out = target_path(name, fmi_version, kind)
    package.build(spec(name, fmi_version, kind), out)
    return out


def targets() -> list[tuple[str, int, str]]:
    return [(n, v, k) for n in NAMES for v, k in VARIANTS[n]]


def build_all(
    force: bool = False, jobs: int = 2, progress: Callable[[Path, bool], None] | None = None
) -> list[tuple[Path, bool]]:
    """Build every FMU (in parallel); returns (path, compiled?) per FMU, in ``targets()`` order.

    ``progress(path, compiled)`` is called as each FMU is done (in the order they finish), so a
    first build that takes minutes says what it is doing.

    Parameters
    ----------
    force : bool
        Recompile even FMUs whose sources did not change.
    jobs : int
        Parallel compilations.
    progress : callable, optional
        Called with (path, compiled?) as each FMU is done.
    """

    def one(t: tuple[str, int, str]) -> tuple[Path, bool]:
        out = target_path(*t)
        done = out, package.build(spec(*t), out, force=force)
        if progress is not None:
            progress(*done)
        return done

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        return list(pool.map(one, targets()))
