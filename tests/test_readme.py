"""Every shell and Python block of README.md (and of docs/*.md) runs, in order, in a fresh folder.

The blocks are extracted by pytest-codeblocks (``extract_from_file``: fences with their language,
and ``<!--pytest.mark.skip(reason=...)-->`` comments above a block); each runs as the reader would
run it: a shell block through ``bash -e`` with this environment's ``cosim`` and ``python`` first on
PATH, a Python block as a script.  The working folder is made once per page and holds only a copy
of ``scenarios/`` (what a checkout gives to the README's commands); the blocks of one page share it,
in page order, as a reader's terminal does: a ``cd`` in a shell block holds for the page's next
blocks.  A stale example fails here.  The one block pytest cannot run, the checkout's own
``make paper`` / ``make test``, carries a skip mark with its reason in the Markdown itself: ``.ci/run``
runs both (the suite, then the paper reproduction).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pytest_codeblocks import extract_from_file

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("**/*.md"))]
LANGS = {"sh": "shell", "bash": "shell", "console": "shell", "python": "python", "py": "python"}


def _blocks():
    out = []
    for page in PAGES:
        for b in extract_from_file(page):
            kind = LANGS.get((b.syntax or "").strip().lower())
            if kind is None:
                continue  # TOML excerpts, diagrams, output listings: not commands
            marks = [eval(m, {"pytest": pytest}) for m in b.marks]  # noqa: S307 - our own Markdown
            rel = page.relative_to(ROOT).as_posix()
            out.append(pytest.param(page, kind, b.code, id=f"{rel}:{b.lineno}", marks=marks))
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """One fresh working folder per page, with a copy of the shipped scenarios (no built FMUs)."""
    made: dict[Path, Path] = {}

    def get(page: Path) -> Path:
        if page not in made:
            work = tmp_path_factory.mktemp(page.stem)
            shutil.copytree(ROOT / "scenarios", work / "scenarios",
                            ignore=shutil.ignore_patterns("*.fmu", "__pycache__", "_build"))
            made[page] = work
        return made[page]

    return get


@pytest.mark.process
@pytest.mark.slow
@pytest.mark.parametrize(("page", "kind", "code"), _blocks())
def test_block_runs(page, kind, code, folders):
    work = folders(page)
    pwd = work / ".pwd"  # the folder the page's last shell block ended in
    if pwd.is_file():
        work = Path(pwd.read_text().strip())
    env = dict(os.environ, MPLBACKEND="Agg",
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    if kind == "shell":
        cmd = ["bash", "-e", "-o", "pipefail", "-c", f"trap 'pwd > {str(pwd)!r}' EXIT\n{code}"]
    else:
        cmd = [sys.executable, "-c", code]
    p = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=1200,
                       stdin=subprocess.DEVNULL)
    assert p.returncode == 0, f"{kind} block failed (exit {p.returncode}):\n{code}\n--- stdout\n" \
                              f"{p.stdout[-3000:]}\n--- stderr\n{p.stderr[-3000:]}"
