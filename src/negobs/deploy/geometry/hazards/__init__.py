"""Negative obstacles from depth: the hazard map of one frame and the path decision.

Public API (docs/hazards.md)::

    from negobs.deploy.geometry.hazards import build_hazard_map, decide_path

    # tree = negobs.cli.params.project_params(path); mount = with_flags(tree.mount, ...)
    params = tree.hazards.with_mount(mount)        # HazardParams: `hazards:` on the mount
    hmap = build_hazard_map(depth_m, intrinsics, imu, params)   # HazardMap
    decision = decide_path(hmap, params)           # PathDecision: GO <d> m / STOP + reason
    hmap.hazards                                   # [Hazard]: kind, footprint, distances, box
    hmap.mask(kinds=("depression",)), hmap.overlay(image)       # for drawing

Deployable: numpy + OpenCV only, never torch or ``negobs.pipeline.synth``.
"""

from negobs.deploy.geometry.hazards.map import (
    CELL_KINDS,
    HAZARD_KINDS,
    NEGATIVE_KINDS,
    Hazard,
    HazardMap,
    build_hazard_map,
)
from negobs.deploy.geometry.hazards.params import HazardParams, HazardSection
from negobs.deploy.geometry.hazards.path import PathDecision, corridor_hazards, decide_path

__all__ = [
    "CELL_KINDS", "HAZARD_KINDS", "NEGATIVE_KINDS", "Hazard", "HazardMap", "HazardParams",
    "HazardSection", "PathDecision", "build_hazard_map", "corridor_hazards", "decide_path",
]
