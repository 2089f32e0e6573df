"""D435i-like depth noise: z-squared error, dropouts, edge holes, 1 mm quantisation."""

from __future__ import annotations

import numpy as np
import pytest

from negobs.pipeline.synth.depth_noise import apply_d435i_noise, depth_rms_m


def _noisy(depth: np.ndarray, **kw) -> np.ndarray:
    return apply_d435i_noise(depth, np.random.default_rng(1), **kw)


def test_error_grows_with_z_squared() -> None:
    flat = {"dropout_rate": 0.0, "edge_hole_px": 0, "quantum_m": 0.0}
    e1 = _noisy(np.full((200, 200), 1.0), **flat) - 1.0
    e3 = _noisy(np.full((200, 200), 3.0), **flat) - 3.0
    assert e1.std() == pytest.approx(depth_rms_m(1.0), rel=0.05)
    assert e3.std() / e1.std() == pytest.approx(9.0, rel=0.08)
    assert abs(e1.mean()) < 0.2 * e1.std()


def test_dropouts_are_missing_and_quantised_to_1mm() -> None:
    out = _noisy(np.full((300, 300), 1.5), dropout_rate=0.05, edge_hole_px=0)
    missing = out == 0
    assert 0.04 < missing.mean() < 0.06
    mm = out[~missing] / 0.001
    np.testing.assert_allclose(mm, np.round(mm), atol=1e-6)
    nan = _noisy(np.full((50, 50), 1.5), dropout_rate=0.05, missing=np.nan)
    assert np.isnan(nan).any() and not (nan == 0).any()


def test_holes_at_depth_edges_and_out_of_range() -> None:
    depth = np.full((40, 40), 1.0)
    depth[:, 20:] = 2.0  # a 1 m step between columns 19 and 20
    depth[0, 0] = 0.0  # already missing stays missing
    depth[5, 5] = 0.1  # closer than the D435i minimum range
    out = _noisy(depth, dropout_rate=0.0, edge_hole_px=2)
    assert (out[:, 18:22] == 0).all()
    assert (out[:, 10] > 0).all() and (out[1:, 30] > 0).all()
    assert out[0, 0] == 0 and out[5, 5] == 0
