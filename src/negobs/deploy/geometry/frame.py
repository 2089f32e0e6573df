"""One depth frame's shared geometry: what several assessors of the same frame would each
compute, computed once.

The incline and edge assessors (and the ride loop's hazard channel) start from the same
products: the level cloud, its filtered (voxel, outlier, normals) copy, the RANSAC planes
and the planes refined on the full cloud, and the hazard map. :class:`FrameGeometry`
memoises each product on the (frozen, hashable) parameters that made it, so two assessors
with the same ``cloud`` / ``planes`` parameters share them and assessors with different
ones do not. The products are read only: no assessor modifies a cloud or a plane list.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.deploy.geometry.cloud import (
    LevelCloud,
    Plane,
    PlaneRegions,
    depth_to_level_cloud,
    filtered_cloud,
    refine_planes,
    segment_planes,
)
from negobs.deploy.geometry.config import CloudParams, PlaneParams
from negobs.deploy.geometry.imu import ImuReading


@dataclass
class FrameGeometry:
    """The shared products of one depth frame (metres), computed on first use."""

    depth: np.ndarray
    intr: Intrinsics
    imu: ImuReading
    hazard_map: Any = None  # the frame's hazard map, when the caller built one (ride)
    _memo: dict[tuple, Any] = field(default_factory=dict, repr=False)

    def _get(self, key: tuple, make: Callable[[], Any]) -> Any:
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    def level_cloud(self, cloud: CloudParams) -> LevelCloud:
        """:func:`depth_to_level_cloud` of the frame."""
        return self._get(("level", cloud), lambda: depth_to_level_cloud(
            self.depth, self.intr, self.imu, cloud))

    def planes(self, cloud: CloudParams, planes: PlaneParams) -> list[Plane]:
        """RANSAC planes of the filtered level cloud (:func:`segment_planes`)."""
        def make() -> list[Plane]:
            pcd = filtered_cloud(self.level_cloud(cloud).points, cloud)
            return segment_planes(pcd, planes)

        return list(self._get(("planes", cloud, planes), make))

    def refined(self, cloud: CloudParams, planes: PlaneParams
                ) -> tuple[list[Plane], PlaneRegions]:
        """:func:`refine_planes` of those planes on the full level cloud."""
        def make() -> tuple[list[Plane], PlaneRegions]:
            return refine_planes(self.level_cloud(cloud).points, self.planes(cloud, planes),
                                 planes)

        new, regions = self._get(("refined", cloud, planes), make)
        return list(new), regions


def frame_geometry(depth_m: np.ndarray, intr: Intrinsics, imu: ImuReading,
                   shared: FrameGeometry | None) -> FrameGeometry:
    """``shared`` when the caller gave one (it must be of this frame), else a fresh one."""
    if shared is None:
        return FrameGeometry(depth_m, intr, imu)
    if shared.depth is not depth_m or shared.imu is not imu:
        raise ValueError("the shared frame geometry is of another frame")
    return shared
