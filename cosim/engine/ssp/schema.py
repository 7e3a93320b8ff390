"""Check the XML files of an SSP against the standard's schemas (``cosim validate SYSTEM``).

The SSP 1.0 XSDs (SSD, SSV, SSM and the common types) ship with fmpy in
``fmpy/ssp/schema``; lxml (which fmpy itself reads XML with) validates against them.
The import (``cosim.engine.ssp.read``) is deliberately lenient where other tools
write otherwise (``unit=""``, ``startElement=""``), so a file can run and still
violate the schema: each violation is reported with its file and line.

The files are untrusted: each is first parsed by ``safexml.parse`` (no DOCTYPE, no
entity declarations, a size limit), and lxml then parses it with entity
resolution, DTD loading and network access off.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path, PurePosixPath

from cosim.engine.ssp.package import Package
from cosim.engine.ssp.safexml import MAX_XML_BYTES, NS, parse

#: root element -> the XSD of its SSP 1.0 file type
SCHEMAS = {
    "ssd:SystemStructureDescription": "SystemStructureDescription.xsd",
    "ssv:ParameterSet": "SystemStructureParameterValues.xsd",
    "ssm:ParameterMapping": "SystemStructureParameterMapping.xsd",
}
#: the file types checked, by suffix
SUFFIXES = (".ssd", ".ssv", ".ssm")


def schema_dir() -> Path:
    """fmpy's copy of the SSP 1.0 schemas."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "ssp" / "schema"


@functools.cache
def _schema(name: str):  # -> lxml.etree.XMLSchema
    from lxml import etree

    # the XSDs are the installed fmpy's own files (trusted); still no network for their imports
    parser = etree.XMLParser(no_network=True, resolve_entities=False)
    return etree.XMLSchema(etree.parse(str(schema_dir() / name), parser))


def violations(data: bytes, label: str) -> list[str]:
    """Each schema violation of one SSP file as ``"<label>, line N: message"`` (empty if valid).

    A file that is not SSP 1.0 (another version, an unknown root) is not checked; malformed
    XML or a DOCTYPE raises ``UserError`` (``safexml.parse``), as the import does.
    """
    from lxml import etree

    root = parse(data, label)
    xsd = SCHEMAS.get(root.tag)
    if xsd is None or root.get("version", "1.0") != "1.0":
        return []
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False)
    doc = etree.fromstring(data, parser)
    schema = _schema(xsd)
    if schema.validate(doc):
        return []
    return [f"{label}, line {e.line}: {_prefixed(e.message)}" for e in schema.error_log]


def _prefixed(message: str) -> str:
    """lxml's ``{namespace}Local`` names as the SSP prefixes write them (``ssd:Connection``)."""
    prefix = {uri: p for p, uri in NS.items()}
    return re.sub(r"\{([^}]*)\}", lambda m: f"{prefix[m[1]]}:" if m[1] in prefix else m[0], message)


def package_files(pkg: Package) -> list[str]:
    """The package's SSD variants first, then its SSV and SSM files (package-relative names)."""
    if pkg.is_dir:
        names = [p.relative_to(pkg.root).as_posix() for p in sorted(pkg.root.rglob("*")) if p.is_file()]
    else:
        names = sorted(pkg.names)
    rest = [n for n in names if PurePosixPath(n).suffix.lower() in SUFFIXES[1:]]
    return pkg.ssd_names() + rest


def check_package(path: str | Path, extra: list[str | Path] = ()) -> list[str]:
    """The schema violations of every SSD, SSV and SSM file of the SSP at ``path``, and of the
    scenario's own SSV files ``extra``."""
    from cosim.engine.ssp.package import open_package

    pkg = open_package(path)
    out: list[str] = []
    for name in package_files(pkg):
        if pkg.exists(name):
            out += violations(pkg.read(name, MAX_XML_BYTES), pkg.label(name))
    for f in extra:
        p = Path(f)
        if p.is_file() and p.stat().st_size <= MAX_XML_BYTES:
            out += violations(p.read_bytes(), str(p))
    return out


__all__ = ["SCHEMAS", "check_package", "schema_dir", "violations"]
