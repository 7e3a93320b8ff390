"""The fault campaign, round 3 (issue 24, items 9, 13, 16-20): each test names the item it holds.

Real processes (``python -m cosim.cli`` and scripts), real signals, real FMUs built from the
project's C sources (``tests/c_fmus/faulty_model.c`` hangs or segfaults, ``fmus/c/test_bounce.c``
is the bouncing mass, ``fmus/c/test_array_ss.c`` the array FMU).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from faults import run_cli
from test_faults import _no_traceback  # the campaign's own helper (issue 13)

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _one_error(r, code: int = 2) -> str:
    """The process exited ``code`` with one ``error:`` line (after any progress lines), no traceback."""
    _no_traceback(r.stderr)
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    if code == 2:
        lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("cosim ")]
        assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return r.stderr


# --- 9. SSP components whose flattened names collide ---------------------------------------------------


@pytest.mark.process
def test_9_ssp_components_whose_flattened_names_collide_exit_2_naming_both(tmp_path):
    import ssp_handmade

    # the hand-made SSP's system `sub` holds `plant`; a top-level component `sub.plant` beside it
    twin = (
        '      <ssd:Component name="sub.plant" source="resources/NominalPlant3.fmu">\n'
        '        <ssd:Connectors><ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>'
        "</ssd:Connectors>\n"
        "      </ssd:Component>\n"
        '      <ssd:System name="sub">'
    )
    ssd = ssp_handmade.SSD_TEXT.replace('      <ssd:System name="sub">', twin, 1)
    ssp = ssp_handmade.write_ssp(tmp_path / "clash.ssp", ssd)
    line = ssp_handmade.line_of(ssd, 'name="sub.plant"')
    for cmd in (["validate", str(ssp)], ["run", str(ssp), "--out", str(tmp_path / "run"), "--no-progress"]):
        err = _one_error(run_cli(*cmd))
        assert "component 'plant' of system 'sub' and the component 'sub.plant'" in err, err
        assert f"at line {line}" in err, err
        assert "rename one of them" in err
    assert not (tmp_path / "run" / "signals.parquet").exists()
