"""The architecture, enforced: layers and import contracts (import-linter), lint (ruff),
and a layout in which every module lives in a layer folder that says what it holds."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "airbrake_ros"
BIN = Path(sys.executable).parent


def _tool(name: str) -> Path:
    exe = BIN / name
    if not exe.is_file():
        pytest.fail(f"{exe} is missing: requirements.txt pins {name} and `make env` installs it")
    return exe


def test_import_contracts_hold():
    """.importlinter: layers import downwards only, rclpy only in ros/ and nodes/, the core
    imports no ROS, CAN or bag library, no import cycles between sibling modules."""
    result = subprocess.run([str(_tool("lint-imports")), "--no-cache"], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout, result.stdout


def test_ruff_passes():
    """ruff.toml: pyflakes, pycodestyle, import order, complexity at most 15 everywhere."""
    result = subprocess.run([str(_tool("ruff")), "check", "--no-cache", "airbrake_ros"],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_no_complexity_exemptions():
    offenders = [str(p.relative_to(REPO)) for p in PACKAGE.rglob("*.py")
                 if "noqa: C901" in p.read_text(encoding="utf-8")]
    assert not offenders, offenders


def test_no_loose_modules_and_every_layer_says_what_it_holds():
    loose = sorted(p.name for p in PACKAGE.glob("*.py") if p.name != "__init__.py")
    assert not loose, f"modules outside a layer folder: {loose}"
    for init in sorted(PACKAGE.rglob("__init__.py")):
        if "__pycache__" in init.parts:
            continue
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
        assert doc and len(doc.split()) >= 12, \
            f"{init.relative_to(REPO)} needs a docstring saying what lives there"
