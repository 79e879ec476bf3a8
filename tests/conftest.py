"""Shared test set-up: hypothesis profiles, the path to ../shared/data, the ``shared_data`` marker.

Profiles: ``quick`` (default, used in CI) and ``long`` (on demand):
``HYPOTHESIS_PROFILE=long python -m pytest``.

``tools/`` is put on ``sys.path``, so tests import the evaluation peers (``baselines``) and the
tools as their scripts do.

Markers (registered in pyproject.toml): ``slow`` (set by hand on the long tests) and
``shared_data``, set here on every test that uses the ``shared_data`` fixture or calls
:func:`shared_path`. ``python -m pytest -m "not slow"`` is the quick run.
"""

from __future__ import annotations

import os
import sys
import types
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("quick", max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "quick"))

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT / "tools"))
SHARED_DATA = Path(os.environ.get("RTCODEC_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))


def shared_path(*parts: str) -> Path:
    """Path under ../shared/data, or skip the test with the reason when it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared data not found at {path} (set RTCODEC_SHARED_DATA to its folder)")
    return path


@pytest.fixture
def shared_data() -> Path:
    """The ../shared/data folder; skips the test when it is absent."""
    return shared_path()


def _names(code: types.CodeType) -> set[str]:
    """Names a function's code uses (globals, locals, attributes), nested functions included."""
    names = set(code.co_names) | set(code.co_varnames)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _names(const)
    return names


def pytest_collection_modifyitems(config, items):
    for item in items:
        function = getattr(item, "function", None)
        uses_helper = function is not None and shared_path.__name__ in _names(function.__code__)
        if uses_helper or "shared_data" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.shared_data)
