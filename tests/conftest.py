"""Shared fixtures (the helpers themselves live in helpers.py)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

#: The sample files shipped in the package.
SAMPLES = Path(__file__).resolve().parents[1] / "gtsam_handeye" / "data" / "samples"


@pytest.fixture(params=["eye_in_hand", "eye_to_hand"])
def setup_name(request: pytest.FixtureRequest) -> str:
    """Both set-ups: camera on the tcp, and camera fixed with the target on the tcp."""
    return str(request.param)


@pytest.fixture()
def files(tmp_path: Path) -> Path:
    """A scratch copy of the shipped sample files (``in/``) and an empty ``out/`` folder."""
    shutil.copytree(SAMPLES, tmp_path / "in")
    (tmp_path / "out").mkdir()
    return tmp_path
