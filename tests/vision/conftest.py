"""Shared fixtures of the vision tests."""

from __future__ import annotations

import pytest

from oins.testing import oins_texture  # noqa: F401


@pytest.fixture(scope="session")
def texture(oins_texture):  # noqa: F811
    return oins_texture
