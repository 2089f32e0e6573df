"""negobs.pipeline.data.dedupe: Hamming distances of perceptual hashes and duplicate groups."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from negobs.pipeline.data import dedupe
from negobs.pipeline.data.dedupe import (
    duplicate_groups,
    hamming,
    image_hashes,
    near_duplicate_pairs,
)


def test_pairs_need_both_hashes_within_threshold() -> None:
    p = ["0000000000000000", "000000000000000f", "00000000000000ff", "ffffffffffffffff"]
    d = ["0000000000000000", "0000000000000001", "ffffffff00000000", "0000000000000000"]
    assert hamming(p[0], p[2]) == 8 and hamming(p[0], p[3]) == 64
    assert near_duplicate_pairs(p, d, 4, 4) == [(0, 1)]
    assert near_duplicate_pairs(p, d, 8, 4) == [(0, 1)]  # (0, 2): dhash 32 bits apart
    assert near_duplicate_pairs(p, d, 8, 32) == [(0, 1), (0, 2)]  # (1, 2): dhash 33 bits
    with pytest.raises(ValueError):
        near_duplicate_pairs(p, d[:2], 4, 4)


def test_groups_are_connected_components() -> None:
    assert duplicate_groups(6, [(4, 5), (1, 2), (2, 4)]) == [0, 1, 1, 3, 1, 1]
    assert duplicate_groups(3, []) == [0, 1, 2]


def test_popcount_fallback_without_numpy2(monkeypatch) -> None:
    rng = np.random.default_rng(0)
    values = rng.integers(0, 2**63, (40,), dtype=np.uint64)
    xor = values[:, None] ^ values[None, :]
    expected = np.array([[bin(int(x)).count("1") for x in row] for row in xor])
    assert (dedupe._popcount64(xor) == expected).all()
    monkeypatch.delattr(np, "bitwise_count", raising=False)
    assert (dedupe._popcount64(xor) == expected).all()


def test_hashes_survive_reencoding_but_separate_different_images(tmp_path) -> None:
    rng = np.random.default_rng(1)
    a = Image.fromarray(rng.integers(0, 255, (12, 16, 3), np.uint8)).resize((549, 412))
    b = Image.fromarray(rng.integers(0, 255, (12, 16, 3), np.uint8)).resize((549, 412))
    a.save(tmp_path / "a.jpg", quality=30)
    with Image.open(tmp_path / "a.jpg") as low:
        pa, da = image_hashes(a)
        pl, dl = image_hashes(low)
    pb, db = image_hashes(b)
    assert hamming(pa, pl) <= 4 and hamming(da, dl) <= 4
    assert hamming(pa, pb) > 10 or hamming(da, db) > 10


# --------------------------------------------------------------------------- scene check


def test_complete_linkage_never_chains() -> None:
    from negobs.pipeline.data.dedupe import complete_linkage

    holds = {(0, 1), (1, 2), (3, 4)}  # 0~1 and 1~2 hold, 0~2 does not

    def same(a: int, b: int) -> bool:
        return (min(a, b), max(a, b)) in holds

    assert complete_linkage(5, [(0, 1), (1, 2), (3, 4)], same) == [0, 0, 2, 3, 3]
    assert complete_linkage(5, [(1, 2), (0, 1), (3, 4)], same) == [0, 1, 1, 3, 3]
    assert complete_linkage(3, [], same) == [0, 1, 2]


def _texture(seed: int, size: tuple[int, int] = (400, 300)) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (size[1] // 8, size[0] // 8), np.uint8)
    img = cv2.resize(img, size, interpolation=cv2.INTER_NEAREST)
    for _ in range(40):
        cv2.circle(img, tuple(int(v) for v in rng.integers(0, 300, 2)), int(rng.integers(4, 30)),
                   int(rng.integers(0, 255)), -1)
    return img


def test_scene_groups_verify_pairs_on_drawn_photos(tmp_path: Path) -> None:
    import cv2

    from negobs.pipeline.data.dedupe import SceneCheck, scene_groups

    a = _texture(1)
    h = np.array([[1.02, 0.03, -6], [-0.02, 0.99, 4], [1e-5, 2e-5, 1]])
    paths = []
    for name, img, quality in (("a", a, 95), ("a_small", cv2.resize(a, (200, 150)), 40),
                               ("a_reshot", cv2.warpPerspective(a, h, (400, 300)), 90),
                               ("b", _texture(2), 95)):
        path = tmp_path / f"{name}.jpg"
        cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, quality])
        paths.append(path)
    every = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    reps, checks = scene_groups(paths, every, SceneCheck())
    assert reps == [0, 0, 0, 3] and checks > 0
    assert scene_groups(paths, every, SceneCheck(method="none"))[0] == [0, 0, 0, 0]
    with pytest.raises(Exception, match="orb or none"):
        SceneCheck(method="sift")
