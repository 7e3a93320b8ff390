"""The AdaptiveController2x2 FMU's interface: the coupled law (``controller/c/mimo_law.c``).

The C model is ``c/controller2x2_model.c`` over the same law ``controller.mimo.CoupledAdaptiveController``
calls, set up by the code the SISO controller FMU uses (``c/controller_setup.c``).  Its model is
the common-factor form G0_ki = M_ki G0 with M = [[1, c], [c, 1]] (the scenario block's ``G0`` and
``coupling``); G0 is given as its sections, as for the SISO FMU.  Value references: inputs
``y_x`` = 1, ``y_y`` = 2, outputs ``u_x`` = 3, ``u_y`` = 4, the controller's signals at 10 + their
index in ``controller.mimo_kernel.SIGNAL_NAMES``; parameters ``N`` = 100, ``lam`` 101, ``delta0``
102, ``P0`` 103, ``p_min`` 104, ``theta_max`` 105, ``coupling`` 106, ``u_max_x`` 107, ``t_on`` 108,
``t_freeze`` 109, ``h`` 110, ``tau0_x`` 111, ``monitor_every`` 112, ``u_max_y`` 113, ``tau0_y`` 114;
G0's sections at 200, 300 + 10 k + ... (as the SISO FMU); ``theta0_i`` 1000 + i
(i = 0 .. 4 (N + 1) - 1, blocks xx, xy, yx, yy, Laguerre coordinates).
"""

from __future__ import annotations

from cosim.controller.mimo_kernel import SIGNAL_NAMES

from .controller_fmu import _INF, law_parameters, real_parameter, section_variables
from .modeldesc import Structure, Variable
from .package import FmuSpec

NMAX = 100      # must match controller2x2_model.c
NPAR = 4 * (NMAX + 1)
PORTS = ("u_x", "u_y", "y_x", "y_y")
#: signals exposed as outputs (u_x, u_y have their own value references, y_x, y_y are the inputs)
SIGNAL_OUTPUTS = tuple(n for n in SIGNAL_NAMES if n not in PORTS)


def _params() -> list[Variable]:
    real = real_parameter
    c = law_parameters(NMAX, "order of each entry K_ij = theta_ij^T alpha(s), eq. (5): 4 (N + 1) parameters",
                       "normalization m^2 = 1 + n_d, n_d' = -delta0 n_d + |z|^2, eq. (17)")
    return [
        c["N"], c["lam"], c["delta0"], c["P0"], c["p_min"],
        real("theta_max", 105, 1e3, "radius of each axis's ball |theta_i| <= theta_max (projection of (18))",
             min=0.0),
        real("coupling", 106, 0.0, "the model's input coupling c: G0_2x2 = diag(G0, G0) [[1, c], [c, 1]]"),
        real("u_max_x", 107, _INF, "saturation |u_x| <= u_max_x after K", min=0.0),
        c["t_on"], c["t_freeze"], c["h"],
        real("tau0_x", 111, 0.0, "1 / high-frequency gain of G0_xx, eq. (10) (0: computed from G0)"),
        c["monitor_every"],
        real("u_max_y", 113, _INF, "saturation |u_y| <= u_max_y after K", min=0.0),
        real("tau0_y", 114, 0.0, "1 / high-frequency gain of G0_yy, eq. (10) (0: computed from G0)"),
    ]


_DESC = {"z_x": "z = y - G0[u], eq. (10), x axis", "z_y": "z, y axis",
         "eps_x": "normalized estimation error, eq. (16b), x", "eps_y": "normalized estimation error, y",
         "m2": "m^2 = 1 + n_d, eq. (17)", "theta_norm": "|Theta| (Laguerre coordinates)",
         "theta_norm_x": "|theta_x| (actuator x's parameters)", "theta_norm_y": "|theta_y|",
         "lambda_min_P": "smallest eigenvalue of P (refreshed every monitor_every steps)",
         "saturated_x": "1 while u_x is clipped", "saturated_y": "1 while u_y is clipped",
         "yhat0_x": "(G0[u])_x", "yhat0_y": "(G0[u])_y", "phi_norm": "|[phi_x, phi_y]|",
         "adapting": "1 while Theta and P follow the law (16)"}


def variables() -> list[Variable]:
    v = [Variable("time", 0, "independent", "continuous", description="simulation time", unit="s")]
    for vr, axis in ((1, "x"), (2, "y")):
        v.append(Variable(f"y_{axis}", vr, "input", "continuous", start=0.0, unit="1",
                          description=f"measured output of the {axis} axis, y = G[u] + d of eq. (1)"))
    for vr, axis in ((3, "x"), (4, "y")):
        v.append(Variable(f"u_{axis}", vr, "output", "discrete", unit="1", initial="calculated",
                          description=f"control of actuator {axis}: -tau0_i sum_j theta_ij^T alpha[z_j], "
                                      "held over the step"))
    for name in SIGNAL_OUTPUTS:
        v.append(Variable(name, 10 + SIGNAL_NAMES.index(name), "output", "discrete", unit="1",
                          initial="calculated", description=f"{_DESC[name]}; the step ending at this time"))
    v += _params()
    v += section_variables()
    v += [Variable(f"theta0_{i}", 1000 + i, "parameter", "fixed", start=0.0,
                   description=f"initial Theta_{i} (blocks xx, xy, yx, yy of N + 1, Laguerre coordinates)")
          for i in range(NPAR)]
    return v


def controller2x2_spec(fmi_version: int = 2) -> FmuSpec:
    """The :class:`~fmus.package.FmuSpec` of the AdaptiveController2x2 FMU (Co-Simulation)."""
    outs = [3, 4] + [10 + SIGNAL_NAMES.index(n) for n in SIGNAL_OUTPUTS]
    return FmuSpec(
        name="AdaptiveController2x2", fmi_version=fmi_version, kind="cs",
        description=("Coupled 2 x 2 robust adaptive jitter-suppression filter (the MIMO eqs. (10)-(18), "
                     "Jafari et al.): vector least squares (16) with normalization (17), projection and "
                     "saturation per axis, model diag(G0, G0) [[1, c], [c, 1]]; the C law of "
                     "controller.mimo.CoupledAdaptiveController"),
        model_sources=("controller2x2_model.c", "controller_setup.c", "mimo_law.c", "expm.c"),
        model_headers=("mimo_law.h", "law_blocks.h", "controller_setup.h", "expm.h"),
        variables=variables(),
        structure=Structure(outputs=[(o, []) for o in outs], initial_unknowns=[(o, []) for o in outs]),
        stop_time=1.0, step_size=1e-4)
