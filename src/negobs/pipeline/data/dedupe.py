"""Duplicate photos: exact (same bytes) and near (re-encoded, resized, re-shot).

Near-duplicates are found with two 64-bit perceptual hashes of the ingested image
(``imagehash.phash``, DCT based, and ``imagehash.dhash``, gradient based): two images are
near-duplicates when BOTH Hamming distances are within their thresholds. Requiring both keeps
photos of similar scenes apart (each hash alone confuses some). Groups are the connected
components of the "is a duplicate of" relation (union-find), so a chain a~b~c is one group.

On look-alike road scenes two close 64-bit hashes are not enough (frames of one drive chain
into one group). :func:`scene_groups` therefore verifies each hash link with local features
(the same picture: correlated thumbnails; else ORB keypoints, Lowe's ratio test and a
RANSAC homography: :func:`homography_inliers`) and joins
two groups only when *every* pair across them verifies (complete linkage), so a group never
chains through links that do not hold against its members (docs/split.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from negobs.core.params import between


def image_hashes(img) -> tuple[str, str]:  # noqa: ANN001 - a PIL image
    """``(phash, dhash)`` of a PIL image as 16-digit hex strings."""
    import imagehash  # lazy: optional extra [data]

    return str(imagehash.phash(img)), str(imagehash.dhash(img))


class UnionFind:
    """Disjoint sets over ``0..n-1``; ``find`` returns the smallest member as representative."""

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        root = i
        while self.parent[root] != root:
            root = self.parent[root]
        while self.parent[i] != root:  # path compression
            self.parent[i], i = root, self.parent[i]
        return root

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            lo, hi = min(ra, rb), max(ra, rb)
            self.parent[hi] = lo


_POPCOUNT8 = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)


def _popcount64(values: np.ndarray) -> np.ndarray:
    """Set bits of each uint64 (``np.bitwise_count`` on numpy >= 2, else a lookup table)."""
    if hasattr(np, "bitwise_count"):
        return np.bitwise_count(values)
    octets = np.ascontiguousarray(values).view(np.uint8).reshape(*values.shape, 8)
    return _POPCOUNT8[octets].sum(axis=-1, dtype=np.uint8)


def _as_uint64(hashes: Sequence[str]) -> np.ndarray:
    return np.array([int(h, 16) for h in hashes], dtype=np.uint64)


def hamming_matrix_pairs(
    hashes: Sequence[str], threshold: int, chunk: int = 2048
) -> set[tuple[int, int]]:
    """Index pairs ``(i, j)``, ``i < j``, whose 64-bit hashes differ in <= ``threshold`` bits."""
    values = _as_uint64(hashes)
    pairs: set[tuple[int, int]] = set()
    n = len(values)
    for start in range(0, n, chunk):
        block = values[start:start + chunk]
        dist = _popcount64(block[:, None] ^ values[None, :])
        ii, jj = np.nonzero(dist <= threshold)
        for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
            i += start
            if i < j:
                pairs.add((i, j))
    return pairs


def hamming(a: str, b: str) -> int:
    """Bits that differ between two hex hashes."""
    return (int(a, 16) ^ int(b, 16)).bit_count()


def near_duplicate_pairs(
    phashes: Sequence[str], dhashes: Sequence[str], phash_threshold: int, dhash_threshold: int
) -> list[tuple[int, int]]:
    """Pairs of near-duplicates: phash AND dhash distance within their thresholds."""
    if len(phashes) != len(dhashes):
        raise ValueError("phashes and dhashes differ in length")
    candidates = hamming_matrix_pairs(phashes, phash_threshold)
    return sorted((i, j) for i, j in candidates
                  if hamming(dhashes[i], dhashes[j]) <= dhash_threshold)


def duplicate_groups(n: int, pairs: Sequence[tuple[int, int]]) -> list[int]:
    """Group representative (smallest index) of each of ``n`` items linked by ``pairs``."""
    uf = UnionFind(n)
    for a, b in pairs:
        uf.union(a, b)
    return [uf.find(i) for i in range(n)]


# --------------------------------------------------------------------------- scene check


@dataclass(frozen=True)
class SceneCheck:
    """How a hash link between two images is verified (params ``split.scene_check``)."""

    method: Literal["orb", "none"] = "orb"  # orb: local features + homography | none: hashes
    features: int = between(1000, lo=8)          # ORB keypoints per image
    ratio: float = between(0.75, lo=0.0, hi=1.0)  # Lowe's ratio test (0 < ratio < 1)
    ransac_px: float = between(5.0, lo=0.0)      # RANSAC reprojection threshold
    min_inliers: int = between(25, lo=4)         # homography inliers for "the same scene"
    same_picture_ncc: float = 0.99  # 64x64 grey thumbnails this correlated: the same picture
                                    # (a re-encode or resize), no features needed

    def __post_init__(self) -> None:
        if self.method not in ("orb", "none"):
            raise ValueError(f"split.scene_check.method must be orb or none, got {self.method!r}")
        if self.features < 8 or self.min_inliers < 4 or not 0 < self.ratio < 1:
            raise ValueError("split.scene_check: features >= 8, min_inliers >= 4, 0 < ratio < 1")


Features = tuple[np.ndarray, np.ndarray | None]  # keypoint xy (k, 2), ORB descriptors (k, 32)
THUMBNAIL_PX = 64


def _grey(path: str | Path) -> np.ndarray | None:
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


def orb_features(path: str | Path, features: int, grey: np.ndarray | None = None) -> Features:
    """ORB keypoints and descriptors of an image file (grey); none when it has no texture."""
    grey = _grey(path) if grey is None else grey
    if grey is None:
        return np.zeros((0, 2), np.float32), None
    keypoints, descriptors = cv2.ORB_create(features).detectAndCompute(grey, None)
    return np.float32([k.pt for k in keypoints]).reshape(-1, 2), descriptors


def thumbnail(grey: np.ndarray | None) -> np.ndarray:
    """A zero-mean, unit-norm 64x64 thumbnail: its dot product with another is their NCC."""
    if grey is None:
        return np.zeros((THUMBNAIL_PX, THUMBNAIL_PX), np.float32)
    t = cv2.resize(grey.astype(np.float32), (THUMBNAIL_PX, THUMBNAIL_PX),
                   interpolation=cv2.INTER_AREA)
    t -= t.mean()
    norm = float(np.linalg.norm(t))
    return t / norm if norm > 0 else t


def homography_inliers(a: Features, b: Features, ratio: float, ransac_px: float) -> int:
    """Matches of ``a`` and ``b`` consistent with one homography (0 when too few matches)."""
    (pa, da), (pb, db) = a, b
    if da is None or db is None or len(pa) < 8 or len(pb) < 8:
        return 0
    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(da, db, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    if len(good) < 8:
        return 0
    src = pa[[m.queryIdx for m in good]]
    dst = pb[[m.trainIdx for m in good]]
    _, mask = cv2.findHomography(src, dst, cv2.RANSAC, ransac_px)
    return int(mask.sum()) if mask is not None else 0


def complete_linkage(n: int, links: Sequence[tuple[int, int]],
                     same: Callable[[int, int], bool]) -> list[int]:
    """Groups of ``n`` items from candidate ``links`` (strongest first), joining two groups
    only when ``same`` holds for every pair across them. Returns each item's smallest member.
    """
    members = {i: [i] for i in range(n)}
    rep = list(range(n))
    for a, b in links:
        ra, rb = rep[a], rep[b]
        if ra == rb or not all(same(x, y) for x in members[ra] for y in members[rb]):
            continue
        lo, hi = min(ra, rb), max(ra, rb)
        for m in members[hi]:
            rep[m] = lo
        members[lo] += members.pop(hi)
    return rep


def scene_groups(paths: Sequence[str | Path], links: Sequence[tuple[int, int]],
                 check: SceneCheck) -> tuple[list[int], int]:
    """Group the images ``paths`` along hash ``links`` (strongest first), each join verified
    by ``check`` against every member (:func:`complete_linkage`). Returns each image's group
    representative and the number of pair checks run."""
    if check.method == "none":
        return duplicate_groups(len(paths), links), 0
    features: dict[int, tuple[np.ndarray, Features]] = {}
    verdicts: dict[tuple[int, int], bool] = {}

    def same(x: int, y: int) -> bool:
        key = (min(x, y), max(x, y))
        if key not in verdicts:
            for k in key:
                if k not in features:
                    grey = _grey(paths[k])
                    features[k] = thumbnail(grey), orb_features(paths[k], check.features, grey)
            (ta, fa), (tb, fb) = features[key[0]], features[key[1]]
            verdicts[key] = (float((ta * tb).sum()) >= check.same_picture_ncc or
                             homography_inliers(fa, fb, check.ratio, check.ransac_px)
                             >= check.min_inliers)
        return verdicts[key]

    return complete_linkage(len(paths), links, same), len(verdicts)
