"""The documentation's sources, without building the site (that is tests/test_docs_browser.py).

The scenario reference is generated from the validator's key tables by docs/_ext/scenario_keys.py;
here it is shown to fail on a key the validator gains or loses, so the page cannot drift. The
tutorial notebook is committed without outputs (the build executes it), and the README stays a
front page.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx", reason="the docs tools are not installed (pip install -e '.[docs]')")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

import scenario_keys  # noqa: E402

from cosim.engine.model import scenario  # noqa: E402


def test_every_validator_key_is_described_and_no_other():
    tables = scenario_keys.check()
    assert [k for k, *_ in tables["run"]] == list(scenario.RUN_KEYS)
    assert [k for k, *_ in tables["components"]] == list(scenario.COMPONENT_KEYS)
    assert {k for k, *_ in tables["tables"]} >= set(scenario.TOP_KEYS) | {"identify"}
    # type and required come from the validator itself
    assert ("stop", "a number", "required") == tables["run"][2][:3]


def test_a_key_added_to_the_validator_fails_the_build(monkeypatch):
    from sphinx.errors import ExtensionError

    monkeypatch.setitem(scenario.RUN_KEYS, "brand_new", ((str,), False))
    with pytest.raises(ExtensionError, match=r"\[run\].*does not describe: \['brand_new'\]"):
        scenario_keys.check()


def test_a_key_removed_from_the_validator_fails_the_build(monkeypatch):
    from sphinx.errors import ExtensionError

    monkeypatch.delitem(scenario.EVENT_KEYS, "value")
    with pytest.raises(ExtensionError, match=r"\[events\].*no longer has: \['value'\]"):
        scenario_keys.check()


def test_the_notebook_is_committed_without_outputs():
    nb = json.loads((ROOT / "docs" / "tutorial.ipynb").read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert len(code) >= 5
    for cell in code:
        assert cell.get("outputs") == [] and cell.get("execution_count") is None, cell["source"][:80]
    # through the public API only
    sources = "".join("".join(c["source"]) for c in code)
    imports = [ln.strip() for ln in sources.splitlines() if ln.strip().startswith(("import ", "from "))]
    allowed = ("cosim", "pathlib", "tempfile", "matplotlib")
    assert all(ln.split()[1].split(".")[0] in allowed for ln in imports), imports
    assert not any(ln.startswith("from cosim") or ln.startswith("import cosim.") for ln in imports), imports


def test_the_readme_is_a_front_page():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 220, len(lines)
