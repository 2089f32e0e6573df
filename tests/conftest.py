"""Shared test settings: quiet, offline, single-threaded where it does not matter."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

for _var, _value in {
    "NO_ALBUMENTATIONS_UPDATE": "1",
    "DVC_NO_ANALYTICS": "1",
    "ITERATIVE_DO_NOT_TRACK": "1",
    "YOLO_OFFLINE": "True",
    "MPLBACKEND": "Agg",
}.items():
    os.environ.setdefault(_var, _value)

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("NEGOBS_SHARED", REPO.parent / "shared"))
REAL_PHOTOS = SHARED / "datasets" / "chitholian-potholes-665"


@pytest.fixture
def real_photos() -> Path:
    """The shared real-photo dataset; tests using it skip when it is absent."""
    if not REAL_PHOTOS.is_dir():
        pytest.skip(f"real-photo dataset not found at {REAL_PHOTOS}")
    return REAL_PHOTOS


def small_ride_config():
    """A short synthetic ride (flat, then a curb) at test size (negobs.pipeline.synth.ride)."""
    from negobs.pipeline.synth.ride import SyntheticRide

    return SyntheticRide(layout="segments", speed_mps=2.0, fps=10.0, flat_m=1.0,
                         approach_m=(2.6, 0.6), segments=("flat", "curb"),
                         color_size=(320, 240), depth_size=(424, 240))


@pytest.fixture(scope="module")
def ride_folder(tmp_path_factory) -> Path:
    """That ride written once per test module."""
    from negobs.pipeline.synth.ride import write_ride

    out = tmp_path_factory.mktemp("ride") / "ride"
    write_ride(out, small_ride_config())
    return out
