"""Depth frame -> level point cloud, and the Open3D operations on it.

The pipeline of chapters 5 and 6: deproject (``negobs.deploy.camera.intrinsics``), level with the
IMU (``negobs.deploy.geometry.imu``), passthrough crop, voxel downsampling, statistical outlier
removal (after downsampling, so the k-NN search stays cheap), normals, RANSAC planes.
Missing depth (0 or NaN) is never a point.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from negobs.core.errors import InputError
from negobs.deploy.camera.intrinsics import Intrinsics, pixel_rays
from negobs.deploy.geometry.config import CloudParams, PlaneParams
from negobs.deploy.geometry.imu import ImuReading, camera_to_level


@functools.lru_cache(maxsize=16)
def cached_rays(intr: Intrinsics, stride: int = 1) -> np.ndarray:
    """Camera-frame rays (Z = 1) of every ``stride``-th pixel, ``(H', W', 3)``, contiguous and
    read only (computed once per camera and stride: the ride asks for them every frame)."""
    rays = pixel_rays(intr) if stride == 1 else np.ascontiguousarray(
        cached_rays(intr)[::stride, ::stride])
    rays.setflags(write=False)
    return rays


@dataclass
class LevelCloud:
    """Points of one depth frame in the level frame (X right, Y forward, Z up)."""

    points: np.ndarray  # (N, 3) float64
    pixels: np.ndarray  # (N, 2) int: column u, row v of each point
    depth: np.ndarray  # (N,) camera-frame depth (m)
    to_level: np.ndarray  # 3x3 camera -> level rotation
    intr: Intrinsics
    stride: int

    def __len__(self) -> int:
        return len(self.points)


def check_depth(depth_m: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """The frame as float64 metres; InputError if it disagrees with the intrinsics or is empty."""
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise InputError(f"depth frame must be 2-D, got shape {depth.shape}")
    if depth.shape != (intr.height, intr.width):
        raise InputError(
            f"depth frame is {depth.shape[1]}x{depth.shape[0]} but the intrinsics say "
            f"{intr.width}x{intr.height}",
            field="width/height",
        )
    depth = depth.astype(np.float64, copy=False)
    if not (np.isfinite(depth) & (depth > 0)).any():
        raise InputError("depth frame has no valid pixel (all zero / NaN)")
    return depth


def depth_to_level_cloud(
    depth_m: np.ndarray, intr: Intrinsics, imu: ImuReading, params: CloudParams
) -> LevelCloud:
    """Deproject the valid pixels (every ``pixel_stride``-th), level them, crop them."""
    depth = check_depth(depth_m, intr)
    s = max(1, int(params.pixel_stride))
    d = depth[::s, ::s]
    rays = cached_rays(intr, s)
    with np.errstate(invalid="ignore"):
        valid = (d > 0) & (d >= params.depth_min_m) & (d <= params.depth_max_m)  # NaN: False
    vv, uu = np.nonzero(valid)
    z = d[valid]
    rot = camera_to_level(imu)
    pts = (rays[valid] @ rot.T) * z[:, None]
    keep = (
        (pts[:, 0] >= params.crop_x_m[0]) & (pts[:, 0] <= params.crop_x_m[1])
        & (pts[:, 2] >= params.crop_z_m[0]) & (pts[:, 2] <= params.crop_z_m[1])
    )
    pixels = np.stack([uu[keep] * s, vv[keep] * s], axis=1)
    return LevelCloud(pts[keep], pixels, z[keep], rot, intr, s)


def to_o3d(points: np.ndarray):
    """An Open3D point cloud of ``(N, 3)`` points."""
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points)))


def filtered_cloud(points: np.ndarray, params: CloudParams):
    """Voxel grid downsampling, then statistical outlier removal, then normals (up-facing)."""
    pcd = to_o3d(points)
    if params.voxel_m > 0:
        pcd = pcd.voxel_down_sample(params.voxel_m)
    if params.sor_neighbors > 0 and len(pcd.points) > params.sor_neighbors:
        pcd, _ = pcd.remove_statistical_outlier(params.sor_neighbors, params.sor_std_ratio)
    if len(pcd.points) >= 3:
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(params.normal_neighbors))
        pcd.orient_normals_to_align_with_direction(np.array([0.0, 0.0, 1.0]))
    return pcd


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . p + offset = 0`` in the level frame, normal unit and facing up."""

    normal: tuple[float, float, float]
    offset: float
    support: int  # inliers on the downsampled cloud

    @property
    def tilt_deg(self) -> float:
        """Angle between the plane and the horizontal (Eq. 5.3 on the levelled cloud)."""
        return math.degrees(math.acos(min(1.0, abs(self.normal[2]))))

    @property
    def distance_to_camera(self) -> float:
        return abs(self.offset)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        return points @ np.asarray(self.normal) + self.offset

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Z of the plane above (x, y) (planes here are never vertical)."""
        a, b, c = self.normal
        return -(a * x + b * y + self.offset) / c


def fit_plane(points: np.ndarray, support: int | None = None) -> Plane:
    """Least-squares plane through ``points`` (smallest eigenvector of the scatter), up-facing."""
    n_pts = len(points)
    centroid = points.sum(axis=0) / n_pts
    scatter = points.T @ points - n_pts * np.outer(centroid, centroid)
    _, vecs = np.linalg.eigh(scatter)
    n = vecs[:, 0]
    if n[2] < 0:
        n = -n
    n = n / np.linalg.norm(n)
    return Plane(tuple(float(v) for v in n), float(-n @ centroid),
                 len(points) if support is None else support)


def fit_plane_trimmed(points: np.ndarray, support: int | None = None,
                      max_points: int = 20000) -> tuple[Plane, np.ndarray]:
    """Least squares, then once more without the points beyond 3 robust sigmas (on at most
    ``max_points`` evenly strided points: a plane needs no more)."""
    step = max(1, len(points) // max_points)
    sample = points[::step]
    plane = fit_plane(sample, support)
    res = np.abs(plane.signed_distance(sample))
    sigma = 1.4826 * np.median(res) + 1e-6
    keep = res <= 3 * sigma
    if keep.sum() >= 3:
        plane = fit_plane(sample[keep], support)
    return plane, np.abs(plane.signed_distance(points)) <= 3 * sigma


def ransac_plane(points: np.ndarray, threshold: float, iterations: int, seed: int
                 ) -> tuple[np.ndarray, float, np.ndarray]:
    """The plane ``n . p = d`` with the most inliers among ``iterations`` random triplets.

    Deterministic for a given ``seed`` (Open3D's ``segment_plane`` is not reproducible between
    calls even when seeded, which made safety verdicts change from run to run).
    Returns ``(unit normal, d, inlier indices)``.
    """
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, len(points), size=(iterations, 3))  # repeats: degenerate, dropped
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    normals = np.cross(b - a, c - a)
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-12
    normals, a = normals[ok] / norm[ok, None], a[ok]
    if len(normals) == 0:
        return np.array([0.0, 0.0, 1.0]), 0.0, np.zeros(0, dtype=np.int64)
    offsets = np.einsum("ij,ij->i", normals, a)
    counts = np.concatenate([
        (np.abs(points @ normals[i:i + 64].T - offsets[i:i + 64]) <= threshold).sum(axis=0)
        for i in range(0, len(normals), 64)  # bounded memory: 64 candidates at a time
    ])
    # locally optimised RANSAC: refit the best few candidates on their inliers, keep the best
    best_n, best_d, best_in = normals[0], float(offsets[0]), np.zeros(0, dtype=np.int64)
    for k in np.argsort(-counts, kind="stable")[:3]:
        n, d = normals[k], float(offsets[k])
        inl = np.flatnonzero(np.abs(points @ n - d) <= threshold)
        for _ in range(3):
            if len(inl) < 3:
                break
            centre = points[inl].mean(axis=0)
            n = np.linalg.svd(points[inl] - centre, full_matrices=False)[2][-1]
            d = float(n @ centre)
            inl = np.flatnonzero(np.abs(points @ n - d) <= threshold)
        if len(inl) > len(best_in):
            best_n, best_d, best_in = n, d, inl
    return best_n, best_d, best_in


def segment_planes(pcd, params: PlaneParams) -> list[Plane]:
    """Repeated RANSAC (:func:`ransac_plane`, seeded): the largest planes, largest first.

    Inliers must also have a normal within ``normal_max_deg`` of the plane's (the thesis's
    normal-plane model); each plane is refitted by least squares on those inliers.
    Planes steeper than 60 deg (walls) are kept out of the list but their points removed.
    """

    pts = np.asarray(pcd.points)
    nrm = np.asarray(pcd.normals) if pcd.has_normals() else None
    remaining = np.arange(len(pts))
    cos_max = math.cos(math.radians(params.normal_max_deg))
    planes: list[Plane] = []
    for _ in range(params.max_planes * 2):
        if len(planes) >= params.max_planes or len(remaining) < max(3, params.min_plane_points):
            break
        n, _, inl = ransac_plane(pts[remaining], params.ransac_threshold_m,
                                 params.ransac_iterations, int(params.seed) + len(planes))
        if len(inl) < params.min_plane_points:
            break
        idx = remaining[inl]
        if nrm is not None:
            agree = np.abs(nrm[idx] @ n) >= cos_max
            accepted = idx[agree]
        else:
            accepted = idx
        remaining = np.setdiff1d(remaining, idx, assume_unique=True)
        if len(accepted) < params.min_plane_points:
            continue
        plane = fit_plane(pts[accepted], support=len(accepted))
        if plane.tilt_deg > 60.0:
            continue
        same = [j for j, q in enumerate(planes)
                if abs(np.dot(q.normal, plane.normal)) >= math.cos(math.radians(2.0))
                and abs(q.offset - plane.offset) <= params.ransac_threshold_m]
        if same:  # a second RANSAC pass over the same surface: keep one plane
            j = same[0]
            planes[j] = Plane(planes[j].normal, planes[j].offset,
                              planes[j].support + plane.support)
        else:
            planes.append(plane)
    return planes


@dataclass
class PlaneRegions:
    """Full-resolution points assigned to planes through a horizontal grid."""

    labels: np.ndarray  # (N,) plane index per point, -1 = none
    cell_ij: np.ndarray  # (N, 2) grid cell of each point
    cell_m: float

    def area_m2(self, mask: np.ndarray) -> float:
        """Horizontal area of the grid cells holding the points of ``mask``."""
        if not mask.any():
            return 0.0
        ij = self.cell_ij[mask]
        ij = ij - ij.min(axis=0)
        key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
        return float((np.bincount(key) > 0).sum()) * self.cell_m ** 2


def assign_to_planes(points: np.ndarray, planes: list[Plane], params: PlaneParams) -> PlaneRegions:
    """Label each point with the plane that best explains its grid cell.

    Per horizontal cell (``cell_m``) the centroid of its points is compared with every plane;
    the closest plane within ``assign_tol_m`` wins the cell (averaging beats the per-point
    noise). Points far (> 3 tolerances) from their cell's plane are left unlabelled.
    """
    n = len(points)
    ij = np.floor(points[:, :2] / params.cell_m).astype(np.int64)
    labels = np.full(n, -1, dtype=np.int64)
    if not planes or n == 0:
        return PlaneRegions(labels, ij, params.cell_m)
    lo = ij.min(axis=0)
    ny = int(ij[:, 1].max() - lo[1]) + 1
    inv = (ij[:, 0] - lo[0]) * ny + (ij[:, 1] - lo[1])
    size = int(inv.max()) + 1
    counts = np.bincount(inv, minlength=size).astype(np.float64)
    occupied = counts > 0
    safe = np.maximum(counts, 1.0)
    normals = np.array([p.normal for p in planes])
    offsets = np.array([p.offset for p in planes])
    r = points @ normals.T + offsets  # (points, planes) signed distances
    n_pl = len(planes)
    flat = (inv[:, None] * n_pl + np.arange(n_pl)).ravel()  # one bincount for all planes
    mean = np.bincount(flat, r.ravel(), size * n_pl).reshape(size, n_pl)
    msq = np.bincount(flat, (r * r).ravel(), size * n_pl).reshape(size, n_pl)
    res = np.abs(mean) / safe[:, None]  # |mean residual| of each cell to each plane
    best = res.argmin(axis=1)
    rows = np.arange(size)
    rms = np.sqrt(msq[rows, best] / safe)
    # the closest plane wins a cell if its mean residual is small and the cell is flat
    # (a cell of scattered points can have its centroid on any plane)
    ok = occupied & (res[rows, best] <= params.assign_tol_m) & (rms <= params.cell_rms_max_m)
    cell_label = np.where(ok, best, -1)
    labels = cell_label[inv]
    has = np.nonzero(labels >= 0)[0]
    point_res = np.abs(r[has, labels[has]])
    labels[has[point_res > 3 * params.assign_tol_m]] = -1
    # points of unassigned (mixed) cells, e.g. at an edge, join the plane they lie on
    lost = np.nonzero(cell_label[inv] < 0)[0]
    if len(lost):
        rl = np.abs(r[lost])
        near = rl.argmin(axis=1)
        ok_pts = rl[np.arange(len(lost)), near] <= params.assign_tol_m / 2
        labels[lost[ok_pts]] = near[ok_pts]
    return PlaneRegions(labels, ij, params.cell_m)


def _dilate_cross(mask: np.ndarray, iterations: int) -> np.ndarray:
    """Binary dilation by the 3x3 cross, ``iterations`` times, zero outside the grid."""
    kernel = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    return cv2.dilate(mask.astype(np.uint8), kernel, iterations=iterations,
                      borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)


def _label8(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """8-connected components of a boolean grid, numbered 1.. in raster order of first pixel
    (the numbering of ``scipy.ndimage.label``, so ties between components break the same way).
    """
    n, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    labels, first = np.unique(comp.ravel(), return_index=True)
    ordered = [int(x) for x in labels[np.argsort(first)] if x != 0]
    remap = np.zeros(n, dtype=np.int32)
    remap[ordered] = np.arange(1, len(ordered) + 1, dtype=np.int32)
    return remap[comp], n - 1


def largest_component(regions: PlaneRegions, label: int, seed_mask: np.ndarray | None = None,
                      bridge_m: float = 0.3) -> np.ndarray:
    """Points of ``label`` in its largest 8-connected group of grid cells (cells up to
    ``bridge_m`` apart count as connected).

    With ``seed_mask`` (a boolean per point), the component holding most seed points wins.
    """
    sel = regions.labels == label
    if not sel.any():
        return sel
    ij = regions.cell_ij[sel]
    lo = ij.min(axis=0)
    grid_ij = ij - lo
    shape = tuple(grid_ij.max(axis=0) + 1)
    grid = np.zeros(shape, dtype=bool)
    grid[grid_ij[:, 0], grid_ij[:, 1]] = True
    # bridge the gaps between the sparse far rows of a depth frame before labelling
    gap = max(0, int(math.ceil(bridge_m / regions.cell_m)) // 2)
    joined = _dilate_cross(grid, gap) if gap else grid
    comp, count = _label8(joined)
    point_comp = comp[grid_ij[:, 0], grid_ij[:, 1]]
    if count <= 1:
        return sel
    weights = None if seed_mask is None else seed_mask[sel].astype(np.float64)
    votes = np.bincount(point_comp, weights=weights, minlength=count + 1)
    votes[0] = -1
    if weights is not None and votes[1:].max() <= 0:
        votes = np.bincount(point_comp, minlength=count + 1)
        votes[0] = -1
    out = np.zeros(len(sel), dtype=bool)
    out[np.nonzero(sel)[0]] = point_comp == int(votes.argmax())
    return out


def refine_planes(points: np.ndarray, planes: list[Plane], params: PlaneParams
                  ) -> tuple[list[Plane], PlaneRegions]:
    """Refit each RANSAC plane of the downsampled cloud on the full-resolution points within
    ``assign_tol_m`` of it (least squares, 3-sigma trimmed), then assign every point to the
    refitted planes. Nearly coplanar surfaces (a 2 deg ramp beside its ground) separate
    better with full-resolution fits."""
    if planes:
        sub = points[:: max(1, len(points) // 40000)]  # a plane needs no more points
        normals = np.array([p.normal for p in planes])
        offsets = np.array([p.offset for p in planes])
        dist = np.abs(sub @ normals.T + offsets)
        nearest = dist.argmin(axis=1)
        close = dist[np.arange(len(sub)), nearest] <= params.assign_tol_m
        new = []
        for i, plane in enumerate(planes):
            own = sub[close & (nearest == i)]
            new.append(plane if len(own) < 50 else fit_plane_trimmed(own, plane.support)[0])
        planes = new
    return planes, assign_to_planes(points, planes, params)
