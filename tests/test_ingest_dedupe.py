"""negobs.data.dedupe: Hamming distances of perceptual hashes and duplicate groups."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from negobs.data import dedupe
from negobs.data.dedupe import duplicate_groups, hamming, image_hashes, near_duplicate_pairs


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
