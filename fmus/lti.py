"""LTI-to-FMU generator: a continuous-time LTI model becomes an FMU.

Used for the plants of eq. (1), y = G(s)[u] (``BeamPlant19``), and eq. (20),
G0(s) (``NominalPlant3``), for the two-axis tip/tilt plant ``BeamPlant2x2``
and for any other LTI model (benchmarks, sweeps).

SISO models (a python-control ``StateSpace`` / ``TransferFunction``, or a list
of :class:`fmus.plants.Section` cascaded with :func:`fmus.plants.cascade`) get
the variables ``u`` and ``y``.  A p x m model is given as a *matrix of
cascades* (``p`` rows of ``m`` entries, each a list of sections or ``None``
for a zero entry; the realization stacks the entries' cascades
block-diagonally, so every block keeps its well-conditioned scaled form) or as
a MIMO ``StateSpace`` (used as realized: build it well conditioned), with
named inputs and outputs.  Optionally the inputs pass through a mixing matrix
with FMU parameters, u_eff = (I + sum_k p_k E_k) u (e.g. the cross-coupling c of
a two-axis mirror), applied in C before the LTI core.

The model is written as a generated C header (``lti_data.h``) next to
``c/lti_model.c``.  Co-Simulation FMUs advance the state exactly for a
zero-order-hold input, x(t+h) = Phi x(t) + Gamma u_eff(t) with
[[Phi, Gamma], [0, I]] = expm([[A, B], [0, 0]] h) computed in C (Pade [13/13],
scaling and squaring) and cached per step size; Model-Exchange FMUs expose
x' = A x + B u_eff, y = C x + D u_eff.  Direct feedthrough is declared in the
ModelStructure per output (D M != 0 for some parameter value).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Union

import numpy as np
from cosim.controller.sections import cascade_abcd

from . import package
from .modeldesc import Structure, Variable
from .package import FmuSpec
from .plants import Section

if TYPE_CHECKING:
    import control

# python-control is imported only for a model given as one of its objects: our plants are
# sections, realized in numpy (controller.sections.cascade_abcd), so checking whether a built FMU
# is current (on every run that names one) never loads it.

VR_TIME, VR_U, VR_Y, VR_X0 = 0, 1, 2, 1000
VR_P0 = 500          # mixing parameters: 500, 501, ...
LTI_BUILD_DIR = package.BUILD_ROOT / "lti"

LtiModel = Union["control.StateSpace", "control.TransferFunction", Sequence[Section]]
#: p x m matrix of cascades: rows of entries, each a list of sections or None (zero)
CascadeMatrix = Sequence[Sequence[Sequence[Section] | None]]
MimoMatrices = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class MixingParameter:
    """A real FMU parameter p entering the input mixing u_eff = (I + sum_k p_k E_k) u.

    Parameters
    ----------
    name
        Variable name in the modelDescription.xml (e.g. ``"c"``).
    pattern
        E_k, an m x m matrix (rows of floats).
    start
        Start value of the parameter.
    description
        For the modelDescription.xml.
    variability
        ``"fixed"`` (settable before the end of initialization: a physical
        property of the device) or ``"tunable"`` (also between steps, CS only
        in effect: the mixing is applied to the held input of each step).
    """

    name: str
    pattern: tuple[tuple[float, ...], ...]
    start: float = 0.0
    description: str = ""
    variability: str = "fixed"


def _checked(model: control.StateSpace) -> control.StateSpace:
    if not model.isctime(strict=False) or (model.dt not in (0, None)):
        raise ValueError(f"the model must be continuous time (dt=0), got dt={model.dt}")
    return model


def _finite(*ms: np.ndarray) -> None:
    if not all(np.all(np.isfinite(m)) for m in ms):
        raise ValueError("the model's matrices contain NaN or infinite entries")


def state_space(model: LtiModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, D) of a continuous-time SISO model, with B and C as vectors and D a float.

    A list of sections is cascaded (well conditioned); a TransferFunction is
    converted by python-control, fine for low orders only: for high orders pass
    sections or a StateSpace (an expanded high-degree polynomial is ill conditioned).
    """
    if isinstance(model, (list, tuple)):
        if not model or not all(isinstance(s, Section) for s in model):
            raise ValueError("a list model must be a non-empty list of fmus.plants.Section")
        A, B, C, D = cascade_abcd(list(model))  # continuous time and SISO by construction
        return _vectors(A, B, C, D)
    import control  # noqa: PLC0415 - the model is one of its objects

    if isinstance(model, control.TransferFunction):
        model = control.ss(model)
    if not isinstance(model, control.StateSpace):
        raise TypeError("expected a control.StateSpace, TransferFunction or list of Section, "
                        f"got {type(model).__name__}")
    _checked(model)
    if model.ninputs != 1 or model.noutputs != 1:
        raise ValueError(f"a SISO model was expected, got {model.ninputs} inputs, {model.noutputs} "
                         "outputs: a MIMO model needs names, pass inputs=[...] and outputs=[...]")
    return _vectors(model.A, model.B, model.C, model.D)


def _vectors(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, ...]:
    """SISO (A, B, C, D) with B and C as vectors and D a float, checked to be finite."""
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1)
    C = np.asarray(C, float).reshape(-1)
    D = float(np.asarray(D, float).reshape(-1)[0])
    if A.shape[0] == 0:
        raise ValueError("the model has no states (a pure gain): nothing to simulate")
    _finite(A, B, C, np.array(D))
    return A, B, C, D


def _is_cascade_matrix(model: object) -> bool:
    return (isinstance(model, (list, tuple)) and bool(model)
            and all(isinstance(row, (list, tuple)) and not isinstance(row, Section) for row in model)
            and not all(isinstance(e, Section) for row in model for e in row))


def state_space_mimo(model: LtiModel | CascadeMatrix) -> MimoMatrices:
    """(A, B, C, D) with B (n, m), C (p, n), D (p, m) of a continuous-time p x m model.

    A matrix of cascades is realized entry by entry (each a :func:`cascade`) and
    the blocks stacked block-diagonally: x = [x_11; x_12; ...], B[:, j] and C[i, :]
    pick the blocks of column j and row i.  Non-minimal where entries share
    dynamics, but every block keeps its scaled, well-conditioned form.  A SISO
    model gives 1 x 1 matrices.
    """
    if _is_cascade_matrix(model):
        rows = [list(r) for r in model]
        m = len(rows[0])
        if m == 0 or any(len(r) != m for r in rows):
            raise ValueError("a cascade matrix needs rows of equal, non-zero length (p x m)")
        blocks = []
        for i, row in enumerate(rows):
            for j, entry in enumerate(row):
                if entry is None or (isinstance(entry, (list, tuple)) and not entry):
                    continue
                if not all(isinstance(s, Section) for s in entry):
                    raise ValueError(f"entry ({i}, {j}) of the cascade matrix must be a list of "
                                     "fmus.plants.Section or None")
                blocks.append((i, j, *(np.asarray(x, float) for x in cascade_abcd(list(entry)))))
        p, n = len(rows), sum(b[2].shape[0] for b in blocks)
        A, B, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n)), np.zeros((p, m))
        o = 0
        for i, j, a, b, c, d in blocks:
            k = a.shape[0]
            A[o:o + k, o:o + k] = a
            B[o:o + k, j] = b[:, 0]
            C[i, o:o + k] = c[0]
            D[i, j] += d[0, 0]
            o += k
    else:
        if isinstance(model, (list, tuple)):
            A, B, C, D = state_space(model)
            return A, B.reshape(-1, 1), C.reshape(1, -1), np.array([[D]])
        import control  # noqa: PLC0415 - only for one of python-control's objects

        if isinstance(model, control.TransferFunction):
            A, B, C, D = state_space(model)
            return A, B.reshape(-1, 1), C.reshape(1, -1), np.array([[D]])
        if not isinstance(model, control.StateSpace):
            raise TypeError("expected a control.StateSpace, a list of Section or a matrix of "
                            f"cascades, got {type(model).__name__}")
        _checked(model)
        A, B, C, D = (np.asarray(x, float) for x in (model.A, model.B, model.C, model.D))
    if A.shape[0] == 0:
        raise ValueError("the model has no states (a pure gain): nothing to simulate")
    _finite(A, B, C, D)
    return A, B, C, D


def _c_array(name: str, values: np.ndarray, ctype: str = "double") -> str:
    fmt = (lambda v: repr(float(v))) if ctype == "double" else (lambda v: str(int(v)) + "u")
    values = np.asarray(values).reshape(-1)
    rows = (", ".join(fmt(v) for v in values[i:i + 4]) for i in range(0, len(values), 4))
    body = ",\n    ".join(rows)
    return f"static const {ctype} {name}[{len(values)}] = {{\n    {body}\n}};\n"


def state_nominals(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Typical magnitude of each state for a unit input: max over w (and inputs) of |((j w I - A)^{-1} B)_i|.

    Solvers scale their absolute tolerances with these (fmpy's CVode: atol = rtol * nominal);
    our states are far from 1 (about 1e-5 to 1e-2 for BeamPlant19), so nominal = 1 would
    make an ME integration inaccurate.  Rounded to 3 digits: only the scale matters.
    """
    n = A.shape[0]
    B = B.reshape(n, -1)
    top = max(1.0, float(np.max(np.abs(np.linalg.eigvals(A)))))
    w = np.concatenate([[0.0], np.logspace(-3, np.log10(10 * top), 300)])
    peak = np.zeros(n)
    for wi in w:
        try:
            resp = np.abs(np.linalg.solve(1j * wi * np.eye(n) - A, B))
            peak = np.maximum(peak, resp.max(axis=1))
        except np.linalg.LinAlgError:   # a pole on the grid (w = 0 for an integrator)
            continue
    peak = np.where(np.isfinite(peak) & (peak > 0), peak, 1.0)
    peak = np.maximum(peak, 1e-12 * peak.max())
    return np.array([float(f"{p:.3g}") for p in peak])


def data_header(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray | float,
                vr_u: Sequence[int] = (VR_U,), vr_y: Sequence[int] = (VR_Y,),
                mixing: Sequence[MixingParameter] = ()) -> str:
    """The generated lti_data.h: matrices row-major, every double printed round-trip exact."""
    n = A.shape[0]
    B2 = np.asarray(B, float).reshape(n, -1)
    C2 = np.asarray(C, float).reshape(-1, n)
    D2 = np.asarray(D, float).reshape(C2.shape[0], B2.shape[1])
    text = ("/* generated by fmus.lti: do not edit (change fmus/plants.py and rebuild) */\n"
            f"#ifndef LTI_DATA_H\n#define LTI_DATA_H\n#define LTI_NX {n}\n#define LTI_NU {B2.shape[1]}\n"
            f"#define LTI_NY {C2.shape[0]}\n#define LTI_NP {len(mixing)}\n"
            + _c_array("lti_A", A) + _c_array("lti_B", B2) + _c_array("lti_C", C2) + _c_array("lti_D", D2)
            + _c_array("lti_nominal", state_nominals(A, B2))
            + _c_array("lti_vr_u", np.asarray(vr_u), "unsigned")
            + _c_array("lti_vr_y", np.asarray(vr_y), "unsigned"))
    if mixing:
        text += (_c_array("lti_p_start", np.array([p.start for p in mixing]))
                 + _c_array("lti_E", np.array([np.asarray(p.pattern, float) for p in mixing]))
                 + _c_array("lti_p_tunable", np.array([p.variability == "tunable" for p in mixing]),
                            "unsigned"))
    return text + "#endif\n"


def _names(given: Sequence[str] | None, count: int, base: str, what: str) -> list[str]:
    if given is None:
        if count == 1:
            return [base]
        raise ValueError(f"a model with {count} {what}s needs names: pass {what}s=[...] "
                         "(only a SISO model gets u and y by default)")
    names = list(given)
    if len(names) != count:
        raise ValueError(f"{len(names)} {what} names given for a model with {count} {what}s")
    if len(set(names)) != count or not all(isinstance(s, str) and s.isidentifier() for s in names):
        raise ValueError(f"{what} names must be distinct identifiers, got {names}")
    return names


def _descriptions(given: str | Sequence[str], names: list[str]) -> list[str]:
    if isinstance(given, str):
        return [given if len(names) == 1 else f"{given} ({n})" for n in names]
    out = list(given)
    if len(out) != len(names):
        raise ValueError(f"{len(out)} descriptions for {len(names)} variables")
    return out


def _check_mixing(mixing: Sequence[MixingParameter], m: int, taken: set[str]) -> None:
    for p in mixing:
        if not p.name.isidentifier() or p.name in taken:
            raise ValueError(f"mixing parameter name {p.name!r} must be a new identifier")
        taken.add(p.name)
        if np.asarray(p.pattern, float).shape != (m, m):
            raise ValueError(f"mixing parameter {p.name!r}: pattern must be {m} x {m}")
        if p.variability not in ("fixed", "tunable"):
            raise ValueError(f"mixing parameter {p.name!r}: variability must be 'fixed' or 'tunable'")
        if not np.isfinite(p.start):
            raise ValueError(f"mixing parameter {p.name!r}: start must be finite")


def lti_spec(model: LtiModel | CascadeMatrix, name: str, fmi_version: int = 2, kind: str = "cs",
             description: str = "",
             input_description: str | Sequence[str] = "plant input (actuator command)",
             output_description: str | Sequence[str] = "plant output y = G(s)[u]", unit: str = "1",
             step_size: float = 1e-4, stop_time: float = 1.0, inputs: Sequence[str] | None = None,
             outputs: Sequence[str] | None = None, mixing: Sequence[MixingParameter] = ()) -> FmuSpec:
    """The :class:`~fmus.package.FmuSpec` of an LTI FMU (inputs, outputs, mixing parameters; states for ME).

    A SISO model without ``inputs``/``outputs`` gets ``u`` (vr 1) and ``y`` (vr 2); a p x m
    model needs ``inputs`` (m names, value references 1..m) and ``outputs`` (p names,
    value references m+1..m+p).  ``mixing`` parameters get value references 500, 501, ...
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    if kind not in ("cs", "me"):
        raise ValueError(f"kind must be 'cs' or 'me', got {kind!r}")
    if not name.isidentifier():
        raise ValueError(f"the FMU name must be a C identifier, got {name!r}")
    siso = inputs is None and outputs is None and not mixing
    if siso:
        A, b, c, d = state_space(model)
        B, C, D = b.reshape(-1, 1), c.reshape(1, -1), np.array([[d]])
    else:
        A, B, C, D = state_space_mimo(model)
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    in_names = _names(inputs, m, "u", "input")
    out_names = _names(outputs, p, "y", "output")
    _check_mixing(mixing, m, set(in_names) | set(out_names) | {"time"})
    vr_u = list(range(VR_U, VR_U + m))
    vr_y = list(range(VR_U + m, VR_U + m + p))
    vr_p = [VR_P0 + k for k in range(len(mixing))]
    variables = [Variable("time", VR_TIME, "independent", "continuous", description="simulation time",
                          unit="s")]
    variables += [Variable(nm, vr, "input", "continuous", description=ds, start=0.0, unit=unit)
                  for nm, vr, ds in zip(in_names, vr_u, _descriptions(input_description, in_names),
                                        strict=True)]
    variables += [Variable(nm, vr, "output", "continuous", description=ds, unit=unit)
                  for nm, vr, ds in zip(out_names, vr_y, _descriptions(output_description, out_names),
                                        strict=True)]
    variables += [Variable(q.name, vr, "parameter", q.variability, description=q.description or
                           f"input mixing u_eff = (I + {q.name} E) u", start=float(q.start), unit="1")
                  for q, vr in zip(mixing, vr_p, strict=True)]
    # structural reach of the mixing: u_eff_k depends on u_j where (I + sum |E|)_kj != 0
    reach = np.eye(m) + sum((np.abs(np.asarray(q.pattern, float)) for q in mixing), np.zeros((m, m)))

    def input_deps(row: np.ndarray) -> list[int]:
        return [vr_u[j] for j in range(m) if np.any((row != 0.0) & (reach[:, j] != 0.0))]

    def param_deps(row: np.ndarray) -> list[int]:
        return [vr for q, vr in zip(mixing, vr_p, strict=True) if np.any(row @ np.asarray(q.pattern, float))]

    feed = [input_deps(D[i]) for i in range(p)]
    if kind == "cs":
        structure = Structure(outputs=[(vr_y[i], feed[i]) for i in range(p)],
                              initial_unknowns=[(vr_y[i], feed[i] + param_deps(D[i])) for i in range(p)])
    else:
        xs = [VR_X0 + i for i in range(n)]
        nominal = state_nominals(A, B)
        dxs = [VR_X0 + n + i for i in range(n)]
        variables += [Variable(f"x_{i + 1}", xs[i], "local", "continuous", start=0.0, initial="exact",
                               nominal=float(nominal[i]),
                               description=f"state {i + 1} of the cascade realization")
                      for i in range(n)]
        variables += [Variable(f"der(x_{i + 1})", dxs[i], "local", "continuous", derivative=xs[i],
                               description=f"time derivative of x_{i + 1}") for i in range(n)]
        y_deps = [[xs[j] for j in range(n) if C[i, j] != 0.0] + feed[i] for i in range(p)]
        d_deps = [[xs[j] for j in range(n) if A[i, j] != 0.0] + input_deps(B[i]) for i in range(n)]
        structure = Structure(
            outputs=[(vr_y[i], y_deps[i]) for i in range(p)],
            derivatives=[(dxs[i], d_deps[i]) for i in range(n)],
            initial_unknowns=([(vr_y[i], y_deps[i] + param_deps(D[i])) for i in range(p)]
                              + [(dxs[i], d_deps[i] + param_deps(B[i])) for i in range(n)]))
    shape = "SISO" if (m, p) == (1, 1) else f"{p}x{m}"
    desc = description or f"{shape} LTI plant of order {n}"
    desc += (": exact zero-order-hold stepping (matrix exponential per step size)" if kind == "cs"
             else ": Model Exchange, x' = A x + B u, y = C x + D u")
    header = (data_header(A, B[:, 0], C[0], float(D[0, 0])) if siso
              else data_header(A, B, C, D, vr_u, vr_y, mixing))
    return FmuSpec(name=name, fmi_version=fmi_version, kind=kind, description=desc,
                   model_sources=("lti_model.c", "expm.c"), model_headers=("expm.h",),
                   variables=variables, structure=structure,
                   generated={"lti_data.h": header},
                   stop_time=stop_time, step_size=step_size)


def build_lti_fmu(model: LtiModel | CascadeMatrix, out_path: str | Path | None = None, *,
                  name: str = "LTIPlant", fmi_version: int = 2, kind: str = "cs", force: bool = False,
                  **spec_kwargs) -> Path:
    """Build an FMU of ``model`` and return its path; cached by content hash.

    Parameters
    ----------
    model
        Continuous-time SISO ``StateSpace``/``TransferFunction`` or a list of sections;
        or (with ``inputs``/``outputs`` names) a p x m matrix of cascades or MIMO ``StateSpace``.
    out_path
        Where to write the ``.fmu``; default ``fmus/_build/lti/<name>_fmi<v>_<kind>_<hash>.fmu``.
        An existing archive with the same content hash is reused.
    name
        modelIdentifier (a C identifier).
    fmi_version
        2 or 3.
    kind
        ``"cs"`` (Co-Simulation) or ``"me"`` (Model Exchange).
    force
        Rebuild even when an archive with the same content hash exists.
    spec_kwargs
        ``description``, ``unit``, ``input_description``, ``output_description``,
        ``step_size``, ``stop_time``, ``inputs``, ``outputs``, ``mixing`` (see ``fmus.lti.lti_spec``).
    """
    spec = lti_spec(model, name, fmi_version, kind, **spec_kwargs)
    if out_path is None:
        short = hashlib.sha256(package.spec_key(spec).encode()).hexdigest()[:12]
        out_path = LTI_BUILD_DIR / f"{name}_fmi{fmi_version}_{kind}_{short}.fmu"
    out_path = Path(out_path)
    package.build(spec, out_path, force=force)
    return out_path
