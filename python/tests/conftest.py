"""Shared fixtures: one Detector (building its GPU pipelines takes 10-40 s on lavapipe) for
the whole test session, and the checkout's paths."""

from pathlib import Path

import pytest

import gated_ssd

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def det() -> gated_ssd.Detector:
    """The shipped weights with every default. Tests do not change its settings."""
    d = gated_ssd.Detector()
    print(f"adapter: {d.adapter}; weights: {d.weights}")
    return d


@pytest.fixture(scope="session")
def six_cam_frames(repo) -> list:
    return sorted((repo / "examples/six_cam/frames").glob("cam*.jpg"))
