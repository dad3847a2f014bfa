"""Shared fixtures. Tests that read ../shared/data skip with a clear message without it."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
MOCAP = SHARED / "data" / "mocap"


def require_shared(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not available: {path} is missing (clone beside ../shared)")
    return path


@pytest.fixture(scope="session")
def robot():
    from humi.robot import default_robot

    return default_robot()


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    return require_shared(MOCAP)
