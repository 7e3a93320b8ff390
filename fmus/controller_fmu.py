"""The AdaptiveController FMU's interface: the law of eq. (18) (``controller/c/adaptive_law.c``).

The C model is ``c/controller_model.c`` over the same law controller.AdaptiveController calls;
this module declares its variables for the modelDescription.xml.  Value references: input
``y`` = 1, output ``u`` = 2, the controller's signals at 10 + their index in
``controller._kernel.SIGNAL_NAMES``; parameters ``N`` = 100, ``lam`` 101, ``delta0`` 102,
``P0`` 103, ``p_min`` 104, ``theta_max`` 105, ``sigma`` 106, ``u_max`` 107, ``t_on`` 108,
``t_freeze`` 109, ``h`` 110, ``tau0`` 111, ``monitor_every`` 112, ``reset_below`` 113;
G0 as its sections: ``G0_sections`` 200, section k (1..8) ``G0_order_k`` 300 + 10 k,
``G0_num_k_j`` 301 + 10 k + j and ``G0_den_k_j`` 304 + 10 k + j (j = 0..2, highest power first,
as :class:`controller.sections.Section`); ``theta0_i`` 1000 + i (i = 0..200, Laguerre coordinates).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from cosim.controller._kernel import SIGNAL_NAMES
from cosim.controller.sections import Section

from .modeldesc import Structure, Variable
from .package import FmuSpec

NMAX = 200      # must match controller_model.c
NSEC = 8
#: signals exposed as outputs (u has its own value reference, y is the input)
SIGNAL_OUTPUTS = tuple(n for n in SIGNAL_NAMES if n not in ("u", "y"))
_INF = 1.7976931348623157e308


def real_parameter(name: str, vr: int, start: float, desc: str, unit: str = "1", **kw: Any) -> Variable:
    """A fixed Float64 parameter."""
    return Variable(name, vr, "parameter", "fixed", start=start, unit=unit, description=desc, **kw)


def law_parameters(nmax: int, n_desc: str, nd_desc: str) -> dict[str, Variable]:
    """The parameters both controller FMUs share, by name (same value references in both)."""
    real = real_parameter
    v = [
        Variable("N", 100, "parameter", "fixed", type="Int32", start=50, min=1, max=nmax, description=n_desc),
        real("lam", 101, 300.0, "Laguerre pole lambda of Lambda(s) = (s + lambda)^(N+1), eq. (5)", "rad/s",
             min=0.0),
        real("delta0", 102, 0.01, nd_desc, "1/s", min=0.0),
        real("P0", 103, 1e6, "P(0) = P0 I of the least squares (16), Laguerre coordinates", min=0.0),
        real("p_min", 104, 1e-6, "floor on lambda_min(P): P = Q + p_min I (covariance monitoring)", min=0.0),
        real("t_on", 108, 0.0, "control and adaptation switch on at t_on", "s"),
        real("t_freeze", 109, 1e30, "theta and P are frozen from t_freeze on (>= 1e30: never)", "s"),
        real("h", 110, 1e-4, "communication step the filters are discretized at (exact ZOH); "
                             "doStep must use it", "s", min=0.0),
        Variable("monitor_every", 112, "parameter", "fixed", type="Int32", start=0, min=0,
                 description="steps between exact lambda_min(P) evaluations (0: one per simulated second)"),
    ]
    return {x.name: x for x in v}


def _params() -> list[Variable]:
    real = real_parameter
    c = law_parameters(NMAX, "filter order of K(s, theta) = theta^T alpha(s), eq. (5): N + 1 parameters",
                       "normalization m^2 = 1 + n_d, n_d' = -delta0 n_d + z^2, eq. (17)")
    return [
        c["N"], c["lam"], c["delta0"], c["P0"], c["p_min"],
        real("theta_max", 105, 1e3, "radius of the projection set |theta| <= theta_max of eq. (18)", min=0.0),
        real("sigma", 106, 0.0, "fixed sigma-modification (0: off)", min=0.0),
        real("u_max", 107, _INF, "saturation |u| <= u_max after K", min=0.0),
        c["t_on"], c["t_freeze"], c["h"],
        real("tau0", 111, 0.0, "1 / high-frequency gain of G0, eq. (10) (0: computed from G0)"),
        c["monitor_every"],
        real("reset_below", 113, 0.0, "covariance resetting Q <- P0 - p_min when lambda_min(P) < "
                                      "reset_below (0: off)", min=0.0),
    ]


def section_variables() -> list[Variable]:
    """G0 as its sections (value references 200, 300 + 10 k + ...; fmus/c/controller_setup.h)."""
    v = [Variable("G0_sections", 200, "parameter", "fixed", type="Int32", start=0, min=0, max=NSEC,
                  description="number of sections of the nominal model G0 (eq. (20): 2)")]
    for k in range(1, NSEC + 1):
        b = 300 + 10 * k
        v.append(Variable(f"G0_order_{k}", b, "parameter", "fixed", type="Int32", start=0, min=0, max=2,
                          description=f"order of section {k} of G0 (1 or 2; unused beyond G0_sections)"))
        v += [Variable(f"G0_num_{k}_{j}", b + 1 + j, "parameter", "fixed", start=0.0,
                       description=f"numerator coefficient {j} of section {k} (highest power first)")
              for j in range(3)]
        v += [Variable(f"G0_den_{k}_{j}", b + 4 + j, "parameter", "fixed", start=0.0,
                       description=f"denominator coefficient {j} of section {k} (monic: G0_den_{k}_0 = 1)")
              for j in range(3)]
    return v


def variables() -> list[Variable]:
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("y", 1, "input", "continuous", start=0.0, unit="1",
                 description="measured output y = G[u] + d of eq. (1)"),
        Variable("u", 2, "output", "discrete", unit="1", initial="calculated",
                 description="control u = -tau0 theta^T alpha[z] of eq. (10), held over the step"),
    ]
    desc = {"z": "z = y - G0[u], eq. (10)", "eps": "normalized estimation error, eq. (15)",
            "m2": "m^2 = 1 + n_d, eq. (17)", "theta_norm": "|theta| (Laguerre coordinates)",
            "lambda_min_P": "smallest eigenvalue of P (refreshed every monitor_every steps)",
            "saturated": "1 while u is clipped at +-u_max", "yhat0": "G0[u]", "phi_norm": "|phi|",
            "adapting": "1 while theta and P follow the law (16)"}
    for name in SIGNAL_OUTPUTS:
        v.append(Variable(name, 10 + SIGNAL_NAMES.index(name), "output", "discrete", unit="1",
                          initial="calculated", description=f"{desc[name]}; the step ending at this time"))
    v += _params()
    v += section_variables()
    v += [Variable(f"theta0_{i}", 1000 + i, "parameter", "fixed", start=0.0,
                   description=f"initial theta_{i} (Laguerre coordinates)") for i in range(NMAX + 1)]
    return v


def g0_parameters(sections: Sequence[Section]) -> dict[str, float | int]:
    """The FMU parameters that give it G0 as these sections (what a scenario writes)."""
    if not 1 <= len(sections) <= NSEC:
        raise ValueError(f"the controller FMU takes 1..{NSEC} sections of G0, got {len(sections)}")
    p: dict[str, float | int] = {"G0_sections": len(sections)}
    for k, sec in enumerate(sections, 1):
        p[f"G0_order_{k}"] = sec.order
        for j, (a, b) in enumerate(zip(sec.num, sec.den, strict=True)):
            p[f"G0_num_{k}_{j}"] = float(a)
            p[f"G0_den_{k}_{j}"] = float(b)
    return p


def controller_spec(fmi_version: int = 2) -> FmuSpec:
    """The :class:`~fmus.package.FmuSpec` of the AdaptiveController FMU (Co-Simulation)."""
    outs = [2] + [10 + SIGNAL_NAMES.index(n) for n in SIGNAL_OUTPUTS]
    return FmuSpec(
        name="AdaptiveController", fmi_version=fmi_version, kind="cs",
        description=("Robust adaptive jitter-suppression filter of eq. (18) (Jafari et al.): least squares "
                     "(16) with normalization (17), projection, covariance floor, sigma-modification and "
                     "saturation, on a Laguerre filter bank; the C law of controller.AdaptiveController"),
        model_sources=("controller_model.c", "controller_setup.c", "adaptive_law.c", "expm.c"),
        model_headers=("adaptive_law.h", "law_blocks.h", "controller_setup.h", "expm.h"),
        variables=variables(),
        structure=Structure(outputs=[(o, []) for o in outs], initial_unknowns=[(o, []) for o in outs]),
        stop_time=1.0, step_size=1e-4)
