"""The ride loop's stages from the params tree's sections: the detector, the hazard map,
incline and edge with ``ride.geometry``'s overrides (used by ``negobs ride`` and the ride
evaluation). Nothing here reads a params file: the CLI loads the tree once."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar

from negobs.core.io import usable_cores
from negobs.deploy.camera.mount import Mount
from negobs.deploy.geometry.config import (
    EdgeParams,
    GeometryParams,
    InclineParams,
    edge_params,
    incline_params,
)
from negobs.deploy.geometry.hazards import HazardSection
from negobs.deploy.localize.config import LocalizeConfig
from negobs.deploy.ride.decide import RideGeometry, RideParams
from negobs.deploy.ride.hazards import hazard_stage
from negobs.deploy.ride.loop import Stages
from negobs.deploy.runtime.detector import OnnxDetector

Assessor = TypeVar("Assessor", InclineParams, EdgeParams)


@dataclass(frozen=True)
class RideSetup:
    """What the ride's stages are built from: the params tree's sections (the CLI hands
    them over one by one: ``params.ride``, ...), the mount with the CLI's flags applied and
    the geometry preset."""

    ride: RideParams
    localize: LocalizeConfig
    geometry: GeometryParams
    hazards: HazardSection
    mount: Mount
    preset: str = "default"


def load_stages(setup: RideSetup, model: Path | None = None) -> Stages:
    """The loop's parameters and stages (+ the detector with ``model``, the hazard map)."""
    ride, mount = setup.ride, setup.mount
    detector = None
    if model is not None:
        detector = OnnxDetector(model, threads=detector_threads(ride))
    hp = setup.hazards.with_mount(mount)
    if ride.geometry.hazard_pixel_stride is not None:
        hp = replace(hp, pixel_stride=ride.geometry.hazard_pixel_stride)
    hazards, missing = hazard_stage(hp)
    incline = _ride_geometry(incline_params(setup.geometry, setup.preset, mount), ride.geometry)
    edge = _ride_geometry(edge_params(setup.geometry, setup.preset, mount), ride.geometry)
    return Stages(ride, setup.localize, incline, edge, detector, hazards, missing)


def detector_threads(ride: RideParams) -> int:
    """onnxruntime threads of the ride's detector: ``ride.detector_threads``, or with 0 one
    when it runs beside the depth channels on several cores (they take the others), else one
    per core this process may use. Never onnxruntime's own 0: its default pool follows the
    physical cores, not this process's CPU affinity (measured: docs/ride.md)."""
    if ride.detector_threads > 0:
        return ride.detector_threads
    cores = usable_cores()
    return 1 if ride.parallel and cores > 1 else cores


def _ride_geometry(params: Assessor, geo: RideGeometry) -> Assessor:
    """Incline or edge parameters with ``ride.geometry``'s cloud and RANSAC overrides."""
    return replace(params, cloud=replace(params.cloud, **geo.cloud_overrides()),
                   planes=replace(params.planes, **geo.plane_overrides()))
