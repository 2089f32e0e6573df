"""The ride loop's stages from a params file: the detector, the hazard map, incline and
edge with ``ride.geometry``'s overrides (used by ``negobs ride`` and the ride evaluation)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from negobs.core.io import usable_cores
from negobs.core.params import load_params
from negobs.deploy.geometry.config import edge_params, incline_params
from negobs.deploy.localize.points import LocalizeConfig
from negobs.deploy.ride.decide import RideParams
from negobs.deploy.ride.hazards import hazard_stage
from negobs.deploy.ride.loop import Stages
from negobs.deploy.runtime.detector import OnnxDetector


def load_stages(params_file: Path, model: Path | None, preset: str,
                mount: dict[str, float | None] | None = None):
    """Parameters and stages of the loop from ``params_file`` (+ the detector, hazard map);
    ``mount``: the CLI's mount flags over ``mount:`` (None = keep)."""

    all_params = load_params(params_file)
    ride = RideParams.from_dict(all_params.get("ride"))
    loc = LocalizeConfig.from_dict(all_params.get("localize"))
    detector = None
    if model is not None:
        detector = OnnxDetector(model, threads=detector_threads(ride))
    hazards, missing = hazard_stage(params_file, pixel_stride=ride.geometry.hazard_pixel_stride,
                                    mount=mount)
    incline = _ride_geometry(incline_params(preset, params_file, mount_overrides=mount),
                             ride.geometry)
    edge = _ride_geometry(edge_params(preset, params_file, mount_overrides=mount),
                          ride.geometry)
    return Stages(ride, loc, incline, edge, detector, hazards, missing)


def detector_threads(ride) -> int:  # noqa: ANN001 - RideParams
    """onnxruntime threads of the ride's detector: ``ride.detector_threads``, or with 0 one
    when it runs beside the depth channels on several cores (they take the others), else one
    per core this process may use. Never onnxruntime's own 0: its default pool follows the
    physical cores, not this process's CPU affinity (measured: docs/ride.md)."""
    if ride.detector_threads > 0:
        return ride.detector_threads
    cores = usable_cores()
    return 1 if ride.parallel and cores > 1 else cores


def _ride_geometry(params, geo):  # type: ignore[no-untyped-def]
    """Incline or edge parameters with ``ride.geometry``'s cloud and RANSAC overrides."""
    return replace(params, cloud=replace(params.cloud, **geo.cloud_overrides()),
                   planes=replace(params.planes, **geo.plane_overrides()))
