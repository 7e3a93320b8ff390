"""An SSP written by hand from the standard's text (SSP chapters 3, 5, 6, 7), for the SSP tests.

Two FMUs (Disturbance, NominalPlant3), the plant inside a nested system
``sub`` reached through the system's connectors; the connection
``dist.d -> sub.u_in`` converts milliradians to radians (ssd:Units) and then
applies ``ssc:LinearTransformation`` factor 2, offset 0.5, so the plant input
is u = 0.002 d + 0.5.  Parameters come from an SSV file bound on the
component (a_1 = 2, omega_1 = 10), and from two bindings on the root system,
which take precedence (SSD: ParameterBindings): an inline parameter set
mapped through an SSM file (``freq`` = 6 -> ``dist.omega_1`` with factor 2,
so omega_1 = 12) and an inline set with ``prefix="dist."`` (phi_1 = 0.25).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from cosim import fmus

SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SSM = "http://ssp-standard.org/SSP1/SystemStructureParameterMapping"

SSD_TEXT = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="{SSC}" xmlns:ssd="{SSD_NS}" xmlns:ssv="{SSV}"
    version="1.0" name="handmade">
  <ssd:System name="top">
    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="tuning">
            <ssv:Parameters>
              <ssv:Parameter name="freq"><ssv:Real value="6.0"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
        <ssd:ParameterMapping source="resources/tuning.ssm"/>
      </ssd:ParameterBinding>
      <ssd:ParameterBinding prefix="dist.">
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="phase">
            <ssv:Parameters>
              <ssv:Parameter name="phi_1"><ssv:Real value="0.25"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="dist" type="application/x-fmu-sharedlibrary" source="resources/Disturbance.fmu">
        <ssd:Connectors>
          <ssd:Connector name="d" kind="output"><ssc:Real unit="mrad"/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/dist.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:System name="sub">
        <ssd:Connectors>
          <ssd:Connector name="u_in" kind="input"><ssc:Real unit="rad"/></ssd:Connector>
          <ssd:Connector name="y_out" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:Elements>
          <ssd:Component name="plant" source="resources/NominalPlant3.fmu" implementation="CoSimulation">
            <ssd:Connectors>
              <ssd:Connector name="u" kind="input"><ssc:Real unit="rad"/></ssd:Connector>
              <ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>
            </ssd:Connectors>
          </ssd:Component>
        </ssd:Elements>
        <ssd:Connections>
          <ssd:Connection startConnector="u_in" endElement="plant" endConnector="u"/>
          <ssd:Connection startElement="plant" startConnector="y" endConnector="y_out"/>
        </ssd:Connections>
      </ssd:System>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="dist" startConnector="d" endElement="sub" endConnector="u_in">
        <ssc:LinearTransformation factor="2.0" offset="0.5"/>
      </ssd:Connection>
    </ssd:Connections>
  </ssd:System>
  <ssd:Units>
    <ssc:Unit name="mrad"><ssc:BaseUnit rad="1" factor="0.001"/></ssc:Unit>
    <ssc:Unit name="rad"><ssc:BaseUnit rad="1"/></ssc:Unit>
  </ssd:Units>
  <ssd:DefaultExperiment startTime="0.0" stopTime="0.5"/>
</ssd:SystemStructureDescription>
"""

SSV_TEXT = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="{SSV}" version="1.0" name="dist">
  <ssv:Parameters>
    <ssv:Parameter name="a_1"><ssv:Real value="2.0"/></ssv:Parameter>
    <ssv:Parameter name="omega_1"><ssv:Real value="10.0"/></ssv:Parameter>
    <ssv:Parameter name="not_a_variable"><ssv:Real value="1.0"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""

SSM_TEXT = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssm:ParameterMapping xmlns:ssm="{SSM}" xmlns:ssc="{SSC}" version="1.0">
  <ssm:MappingEntry source="freq" target="dist.omega_1">
    <ssc:LinearTransformation factor="2.0" offset="0.0"/>
  </ssm:MappingEntry>
</ssm:ParameterMapping>
"""

#: what the import must make of it
A1, OMEGA1, PHI1 = 2.0, 12.0, 0.25
FACTOR, OFFSET = 0.002, 0.5  # mrad -> rad (0.001), then 2 x + 0.5


def files(ssd: str = SSD_TEXT) -> dict[str, bytes]:
    return {
        "SystemStructure.ssd": ssd.encode(),
        "resources/dist.ssv": SSV_TEXT.encode(),
        "resources/tuning.ssm": SSM_TEXT.encode(),
        "resources/Disturbance.fmu": Path(fmus.fmu_path("Disturbance", 2, "cs")).read_bytes(),
        "resources/NominalPlant3.fmu": Path(fmus.fmu_path("NominalPlant3", 2, "cs")).read_bytes(),
    }


def write_ssp(
    path: Path, ssd: str = SSD_TEXT, extra: dict[str, bytes] | None = None, drop: tuple[str, ...] = ()
) -> Path:
    """The hand-made SSP as an archive (optionally with a changed SSD, extra or dropped entries)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in {**files(ssd), **(extra or {})}.items():
            if name not in drop:
                z.writestr(name, data)
    return path


def write_folder(path: Path, ssd: str = SSD_TEXT) -> Path:
    """The hand-made SSP unpacked into a folder."""
    for name, data in files(ssd).items():
        (path / name).parent.mkdir(parents=True, exist_ok=True)
        (path / name).write_bytes(data)
    return path


def line_of(text: str, needle: str) -> int:
    """1-based line of the first occurrence of ``needle`` in ``text``."""
    return text[: text.index(needle)].count("\n") + 1
