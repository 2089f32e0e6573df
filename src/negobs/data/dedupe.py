"""Duplicate photos: exact (same bytes) and near (re-encoded, resized, re-shot).

Near-duplicates are found with two 64-bit perceptual hashes of the ingested image
(``imagehash.phash``, DCT based, and ``imagehash.dhash``, gradient based): two images are
near-duplicates when BOTH Hamming distances are within their thresholds. Requiring both keeps
photos of similar scenes apart (each hash alone confuses some). Groups are the connected
components of the "is a duplicate of" relation (union-find), so a chain a~b~c is one group.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def image_hashes(img) -> tuple[str, str]:  # noqa: ANN001 - a PIL image
    """``(phash, dhash)`` of a PIL image as 16-digit hex strings."""
    import imagehash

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
