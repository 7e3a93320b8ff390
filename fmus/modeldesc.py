"""modelDescription.xml for FMI 2.0 and FMI 3.0 from one list of variables.

The same :class:`Variable` list (value references, causality, units, ranges)
feeds both FMI versions, so an FMI2 and an FMI3 build of a model expose the
same interface.  Dependencies in :class:`Structure` are given as value
references; FMI 2.0 needs 1-based variable indices, converted here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

GENERATION_TOOL = "jitter-cosim fmus 0.1.0"

#: SI base-unit exponents of the units our FMUs use.
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "1/s": {"s": -1},
}


@dataclass(frozen=True)
class Dimension:
    """One FMI 3 ``<Dimension>`` of an array: a fixed ``start`` or a structural parameter's ``vr``."""

    start: int | None = None
    vr: int | None = None


@dataclass(frozen=True)
class Variable:
    """One model variable, described once for both FMI versions."""

    name: str
    vr: int
    causality: str                 # independent | input | output | parameter | local | structuralParameter
    variability: str               # continuous | tunable | fixed | discrete
    type: str = "Float64"          # FMI 3 type name: Float64 (FMI2 Real) | Int32 (FMI2 Integer) | Boolean |
                                   # String | Enumeration (FMI 2 and 3); Float32, Int8..UInt64 (FMI 3 only)
    description: str = ""
    start: float | int | None = None
    initial: str | None = None
    unit: str | None = None
    min: float | int | None = None
    max: float | int | None = None
    derivative: int | None = None  # value reference of the state this is the derivative of
    nominal: float | None = None
    declared_type: str | None = None  # Enumeration: the type's name; its items are in ``items``
    items: tuple[tuple[str, int], ...] = ()
    dimensions: tuple[Dimension, ...] = ()  # FMI 3 arrays (start: the elements, row-major, as a tuple)


@dataclass
class Structure:
    """ModelStructure: (value reference, dependencies or None = 'depends on everything')."""

    outputs: list[tuple[int, list[int] | None]] = field(default_factory=list)
    derivatives: list[tuple[int, list[int] | None]] = field(default_factory=list)
    initial_unknowns: list[tuple[int, list[int] | None]] = field(default_factory=list)
    #: Model Exchange event indicators (value references of local continuous Float64 variables):
    #: FMI 2 writes their number (numberOfEventIndicators), FMI 3 one <EventIndicator> each
    event_indicators: list[tuple[int, list[int] | None]] = field(default_factory=list)


@dataclass
class ModelInfo:
    """Everything of a modelDescription.xml except the variables."""

    name: str
    description: str
    guid: str
    kind: str                        # "cs" | "me"
    source_files: list[str]
    generation_date: str
    stop_time: float = 1.0
    step_size: float = 1e-4
    tolerance: float | None = None  # DefaultExperiment tolerance (test FMUs)
    fixed_internal_step: float | None = None  # FMI 3 CS only
    step_events: bool = False  # ME: completedIntegratorStep may ask for event mode (FMI 3 declares it)


def _num(x: float | int | bool | str | tuple) -> str:
    if isinstance(x, tuple):  # an FMI 3 array's start values, space separated
        return " ".join(_num(e) for e in x)
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, str):
        return x
    return str(x) if isinstance(x, int) else repr(float(x))


#: FMI 2.0 element of each type (FMI 3 names); the FMI 3-only types have none
FMI2_TAGS = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String",
             "Enumeration": "Enumeration"}


def _type_definitions(variables: list[Variable], indent: str, fmi3: bool) -> list[str]:
    """TypeDefinitions of the Enumeration variables' declared types."""
    types: dict[str, tuple[tuple[str, int], ...]] = {}
    for v in variables:
        if v.declared_type:
            types.setdefault(v.declared_type, v.items)
    if not types:
        return []
    lines = [f"{indent}<TypeDefinitions>"]
    for name, items in types.items():
        inner = [f"{indent}    <Item{_attrs([('name', n), ('value', k)])}/>" for n, k in items]
        if fmi3:
            lines += [f"{indent}  <EnumerationType name={quoteattr(name)}>", *inner,
                      f"{indent}  </EnumerationType>"]
        else:
            lines += [f"{indent}  <SimpleType name={quoteattr(name)}>", f"{indent}   <Enumeration>",
                      *inner, f"{indent}   </Enumeration>", f"{indent}  </SimpleType>"]
    lines.append(f"{indent}</TypeDefinitions>")
    return lines


def _attrs(pairs: list[tuple[str, object]]) -> str:
    return "".join(f" {k}={quoteattr(str(v))}" for k, v in pairs if v is not None and v != "")


def _units_xml(variables: list[Variable], indent: str) -> list[str]:
    used = sorted({v.unit for v in variables if v.unit})
    if not used:
        return []
    lines = [f"{indent}<UnitDefinitions>"]
    for u in used:
        base = UNITS[u]
        inner = f"<BaseUnit{_attrs(list(base.items()))}/>" if base else ""
        lines.append(f'{indent}  <Unit name={quoteattr(u)}>{inner}</Unit>' if inner
                     else f"{indent}  <Unit name={quoteattr(u)}/>")
    lines.append(f"{indent}</UnitDefinitions>")
    return lines


_LOG_CATEGORIES = [("logStatusError", "Errors: misuse of the FMU and failures (always logged)"),
                   ("logAll", "Debug messages (only with logging on)")]


def _default_experiment(info: ModelInfo) -> str:
    pairs = [("startTime", "0.0"), ("stopTime", _num(info.stop_time)), ("stepSize", _num(info.step_size))]
    if info.tolerance is not None:
        pairs.insert(2, ("tolerance", _num(info.tolerance)))
    return f"  <DefaultExperiment{_attrs(pairs)}/>"


def _header(version: str, info: ModelInfo, id_attr: str, n_indicators: int = 0) -> str:
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription'
            + _attrs([("fmiVersion", version), ("modelName", info.name), (id_attr, info.guid),
                      ("description", info.description), ("generationTool", GENERATION_TOOL),
                      ("generationDateAndTime", info.generation_date),
                      ("variableNamingConvention", "flat")])
            + (f' numberOfEventIndicators="{n_indicators}"' if version == "2.0" else "") + ">")


def _document(version: str, info: ModelInfo, id_attr: str, interface: list[str], variables: list[Variable],
              variable_lines: list[str], structure_lines: list[str], n_indicators: int = 0) -> str:
    """The parts both FMI versions share, around the version-specific pieces."""
    lines = [_header(version, info, id_attr, n_indicators), *interface, *_units_xml(variables, "  "),
             *_type_definitions(variables, "  ", version.startswith("3")), "  <LogCategories>"]
    lines += [f"    <Category{_attrs([('name', n), ('description', d)])}/>" for n, d in _LOG_CATEGORIES]
    lines += ["  </LogCategories>", _default_experiment(info), "  <ModelVariables>", *variable_lines,
              "  </ModelVariables>", "  <ModelStructure>", *structure_lines, "  </ModelStructure>",
              "</fmiModelDescription>"]
    return "\n".join(lines) + "\n"


def _limits(v: Variable) -> list[tuple[str, object]]:
    return [("min", None if v.min is None else _num(v.min)), ("max", None if v.max is None else _num(v.max)),
            ("start", None if v.start is None else _num(v.start)),
            ("nominal", None if v.nominal is None else _num(v.nominal))]


def fmi2_xml(info: ModelInfo, variables: list[Variable], structure: Structure) -> str:
    """FMI 2.0 modelDescription.xml text (dependencies as 1-based variable indices)."""
    index = {v.vr: i for i, v in enumerate(variables, 1)}
    element = "CoSimulation" if info.kind == "cs" else "ModelExchange"
    caps = [("modelIdentifier", info.name)]
    if info.kind == "cs":
        caps.append(("canHandleVariableCommunicationStepSize", "true"))
    caps += [("canGetAndSetFMUstate", "true"), ("canSerializeFMUstate", "true"),
             ("canNotUseMemoryManagementFunctions", "true")]
    interface = [f"  <{element}{_attrs(caps)}>", "    <SourceFiles>",
                 *[f"      <File name={quoteattr(f)}/>" for f in info.source_files],
                 "    </SourceFiles>", f"  </{element}>"]
    var_lines = []
    for i, v in enumerate(variables, 1):
        sv = _attrs([("name", v.name), ("valueReference", v.vr), ("description", v.description),
                     ("causality", v.causality), ("variability", v.variability), ("initial", v.initial)])
        tag = FMI2_TAGS[v.type]
        deriv = index[v.derivative] if v.derivative is not None else None
        ta = _attrs([("declaredType", v.declared_type), ("unit", v.unit if tag == "Real" else None),
                     *_limits(v), ("derivative", deriv)])
        var_lines += [f"    <!-- index {i} -->", f"    <ScalarVariable{sv}>", f"      <{tag}{ta}/>",
                      "    </ScalarVariable>"]
    struct_lines: list[str] = []
    for section, items in (("Outputs", structure.outputs), ("Derivatives", structure.derivatives),
                           ("InitialUnknowns", structure.initial_unknowns)):
        if not items:
            continue
        struct_lines.append(f"    <{section}>")
        for vr, deps in sorted(items, key=lambda it: index[it[0]]):
            dep = None if deps is None else " ".join(str(index[d]) for d in sorted(deps, key=index.get))
            attr = f' index="{index[vr]}"' + ("" if dep is None else f' dependencies="{dep}"')
            struct_lines.append(f"      <Unknown{attr}/>")
        struct_lines.append(f"    </{section}>")
    return _document("2.0", info, "guid", interface, variables, var_lines, struct_lines,
                     len(structure.event_indicators))


def fmi3_xml(info: ModelInfo, variables: list[Variable], structure: Structure) -> str:
    """FMI 3.0 modelDescription.xml text (dependencies as value references)."""
    caps = [("modelIdentifier", info.name)]
    if info.kind == "cs":
        caps.append(("canHandleVariableCommunicationStepSize", "true"))
    if info.kind == "cs" and info.fixed_internal_step is not None:
        caps.append(("fixedInternalStepSize", _num(info.fixed_internal_step)))
    caps += [("canGetAndSetFMUState", "true"), ("canSerializeFMUState", "true")]
    if info.kind == "me" and info.step_events:  # FMI 3's default is false: the importer may skip the call
        caps.append(("needsCompletedIntegratorStep", "true"))
    if info.kind == "cs":
        caps.append(("hasEventMode", "false"))
    interface = [f"  <{'CoSimulation' if info.kind == 'cs' else 'ModelExchange'}{_attrs(caps)}/>"]
    var_lines = []
    for v in variables:
        limits = _limits(v)
        if v.type in ("String", "Binary"):  # FMI 3 writes their start values as <Start> elements
            limits = [(k, x) for k, x in limits if k != "start"]
        a = _attrs([("name", v.name), ("valueReference", v.vr), ("description", v.description),
                    ("causality", v.causality), ("variability", v.variability), ("initial", v.initial),
                    ("declaredType", v.declared_type),
                    ("unit", v.unit if v.type in ("Float64", "Float32") else None), *limits,
                    ("derivative", v.derivative)])
        if v.type in ("String", "Binary") and v.start is not None:
            start = f"      <Start value={quoteattr(str(v.start))}/>"  # Binary: xs:hexBinary text
            var_lines += [f"    <{v.type}{a}>", start, f"    </{v.type}>"]
        elif v.dimensions:
            dims = [f"      <Dimension{_attrs([('start', d.start), ('valueReference', d.vr)])}/>"
                    for d in v.dimensions]
            var_lines += [f"    <{v.type}{a}>", *dims, f"    </{v.type}>"]
        else:
            var_lines.append(f"    <{v.type}{a}/>")
    struct_lines = []
    for tag, items in (("Output", structure.outputs), ("ContinuousStateDerivative", structure.derivatives),
                       ("InitialUnknown", structure.initial_unknowns),
                       ("EventIndicator", structure.event_indicators)):
        for vr, deps in items:
            dep = "" if deps is None else f' dependencies="{" ".join(str(d) for d in sorted(deps))}"'
            struct_lines.append(f'    <{tag} valueReference="{vr}"{dep}/>')
    return _document("3.0", info, "instantiationToken", interface, variables, var_lines, struct_lines)


def build_description_xml(model_identifier: str, source_files: list[str]) -> str:
    """FMI 3.0 sources/buildDescription.xml."""
    files = "\n".join(f"      <SourceFile name={quoteattr(f)}/>" for f in source_files)
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
            f"  <BuildConfiguration modelIdentifier={quoteattr(model_identifier)}>\n"
            f'    <SourceFileSet language="C99">\n{files}\n    </SourceFileSet>\n'
            f'    <Library name="m"/>\n'
            f"  </BuildConfiguration>\n</fmiBuildDescription>\n")
