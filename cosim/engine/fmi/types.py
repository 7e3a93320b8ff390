"""FMI variable types: the names cosim uses, their C types, ranges and FMI functions.

FMI 2 names ``Real`` / ``Integer`` are read as the FMI 3 names ``Float64`` / ``Int32``
(``CANON``), so every port has one FMI 3 type name whatever the FMU's version.
"""

from __future__ import annotations

from ctypes import (
    c_bool,
    c_char_p,
    c_double,
    c_float,
    c_int,
    c_int8,
    c_int16,
    c_int32,
    c_int64,
    c_uint8,
    c_uint16,
    c_uint32,
    c_uint64,
    c_void_p,
)
from typing import Any

REAL_TYPES = ("Real", "Float64")
INT_TYPES = (
    "Integer",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Enumeration",
)
#: FMI 2 type names fmpy reports -> the FMI 3 name cosim uses for every port type
CANON = {"Real": "Float64", "Integer": "Int32"}
FLOAT_TYPES = ("Float64", "Float32")
#: the types a port can have; Clock is refused with a reason (``port_type``)
PORT_TYPES = FLOAT_TYPES + INT_TYPES + ("Boolean", "String", "Binary")
#: C type of each port type in the FMI 3 API (Enumeration is read and written as Int64)
CTYPES3 = {
    "Float64": c_double, "Float32": c_float, "Int8": c_int8, "UInt8": c_uint8, "Int16": c_int16,
    "UInt16": c_uint16, "Int32": c_int32, "UInt32": c_uint32, "Int64": c_int64, "UInt64": c_uint64,
    "Enumeration": c_int64, "Boolean": c_bool, "String": c_char_p, "Binary": c_void_p,
}  # fmt: skip
#: FMI 2: Real, Integer (also Enumeration), Boolean (an int), String
CTYPES2 = {
    "Float64": c_double, "Int32": c_int32, "Enumeration": c_int32, "Boolean": c_int, "String": c_char_p,
}  # fmt: skip
#: value range of each integer type (FMI 2 Enumeration is an Integer, FMI 3's an Int64)
INT_RANGE = {
    "Int8": (-(2**7), 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-(2**15), 2**15 - 1),
    "UInt16": (0, 2**16 - 1), "Int32": (-(2**31), 2**31 - 1), "UInt32": (0, 2**32 - 1),
    "Int64": (-(2**63), 2**63 - 1), "UInt64": (0, 2**64 - 1), "Enumeration": (-(2**63), 2**63 - 1),
}  # fmt: skip
REFUSED_TYPES = {
    "Clock": "Clock variables activate model partitions (FMI 3 Scheduled Execution and clocked "
    "Co-Simulation), which cosim does not run: the master has no clock ticks to give or take",
}
STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


def ctype(fmi3: bool, vtype: str) -> Any:
    """The C type of a value of ``vtype`` in FMI 3 (``fmi3``) or FMI 2."""
    return (CTYPES3 if fmi3 else CTYPES2)[vtype]


def fn_name(fmi3: bool, kind: str, vtype: str) -> str:
    """The FMI function that gets (``kind="get"``) or sets a value of ``vtype``."""
    verb = "Get" if kind == "get" else "Set"
    if fmi3:
        return f"fmi3{verb}{'Int64' if vtype == 'Enumeration' else vtype}"
    suffix = {"Float64": "Real", "Int32": "Integer", "Enumeration": "Integer"}.get(vtype, vtype)
    return f"fmi2{verb}{suffix}"
