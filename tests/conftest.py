"""Shared fixtures (the helpers themselves live in helpers.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(params=["eye_in_hand", "eye_to_hand"])
def setup_name(request: pytest.FixtureRequest) -> str:
    """Both set-ups: camera on the tcp, and camera fixed with the target on the tcp."""
    return str(request.param)
