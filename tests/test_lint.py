"""The tree passes ruff: lint (``ruff check``) and formatting (``ruff format --check``), as pyproject.toml sets them."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", *args], capture_output=True, text=True, cwd=REPO)


def test_ruff_check_is_clean():
    result = _ruff("check", str(REPO))
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_format_check_is_clean():
    result = _ruff("format", "--check", str(REPO))
    assert result.returncode == 0, result.stdout + result.stderr
