"""The D4xx sensor model of the evaluation (`negobs.pipeline.synth.depth_noise.apply_d4xx_noise`):
correlated error, side bands, flying pixels, blob holes, far garbage, determinism, speed."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from negobs.pipeline.synth.depth_noise import SensorModel, apply_d4xx_noise, correlated_field

H, W = 480, 848
#: everything off: each test turns on the one effect it measures
QUIET = SensorModel(subpixel=0.0, dropout_rate=0.0, quantum_m=0.0, correlated_rel=0.0,
                    edge_px=0, left_band_px=0.0, right_band_px=0.0, hole_fraction=0.0,
                    far_rate=0.0)


def _plane(z: float) -> np.ndarray:
    return np.full((H, W), z)


def _model(**kw: float) -> SensorModel:
    from dataclasses import replace

    return replace(QUIET, **kw)


def _autocorr(err: np.ndarray, lag: int) -> float:
    a, b = err[:, :-lag].ravel(), err[:, lag:].ravel()
    return float(np.corrcoef(a, b)[0, 1])


def test_correlated_error_has_the_stated_std_and_length() -> None:
    z = 2.0
    noisy = apply_d4xx_noise(_plane(z), np.random.default_rng(0),
                             _model(correlated_rel=0.01, corr_length_px=20.0))
    err = noisy - z
    assert np.all(noisy > 0)
    assert abs(err.std() - 0.01 * z) < 1e-3  # 1 % of z
    assert _autocorr(err, 1) > 0.95  # smooth, not white
    assert 0.25 < _autocorr(err, 20) < 0.5  # 1/e = 0.37 at the correlation length
    assert abs(_autocorr(err, 80)) < 0.15
    # the field alone: unit std, and longer lengths correlate further
    short = correlated_field((H, W), np.random.default_rng(1), 5.0)
    assert abs(short.std() - 1.0) < 1e-4 and _autocorr(short, 20) < 0.1
    for length in (1.0, 5.0, 7.0, 40.0):  # the full-resolution and the coarse grids
        assert correlated_field((121, 161), np.random.default_rng(1), length).shape == (121, 161)


def test_the_error_grows_with_depth_and_adds_to_the_white_error() -> None:
    rng = np.random.default_rng(2)
    near = apply_d4xx_noise(_plane(1.0), rng, _model(correlated_rel=0.02)) - 1.0
    far = apply_d4xx_noise(_plane(3.0), rng, _model(correlated_rel=0.02)) - 3.0
    assert far.std() == pytest.approx(3 * near.std(), rel=0.05)
    white = apply_d4xx_noise(_plane(3.0), rng, _model(subpixel=0.08)) - 3.0
    assert _autocorr(white, 1) < 0.05 and white.std() == pytest.approx(
        3.0 ** 2 * 0.08 / (447.0 * 0.05), rel=0.05)


def test_invalid_bands_on_the_left_and_right() -> None:
    noisy = apply_d4xx_noise(_plane(1.5), np.random.default_rng(3),
                             _model(left_band_px=48.0, right_band_px=32.0))
    valid = noisy > 0
    left = np.argmax(valid, axis=1)  # first valid column per row
    right = W - 1 - np.argmax(valid[:, ::-1], axis=1)
    assert abs(np.median(left) - 48) < 10 and abs(np.median(W - 1 - right) - 32) < 10
    assert left.std() > 2  # ragged, row to row
    assert valid[:, 120:W - 120].all()  # nothing missing in between
    # the widths are meant at 848 px and scale with the frame
    small = apply_d4xx_noise(np.full((120, 212), 1.5), np.random.default_rng(3),
                             _model(left_band_px=48.0, right_band_px=0.0))
    assert abs(np.median(np.argmax(small > 0, axis=1)) - 12) < 4


def test_flying_pixels_lie_between_the_two_sides_of_a_jump() -> None:
    depth = _plane(1.0)
    depth[:, W // 2:] = 3.0
    fly = apply_d4xx_noise(depth, np.random.default_rng(4), _model(edge_px=1, flying_rate=1.0))
    edge = fly[:, W // 2 - 1:W // 2 + 1]
    assert np.all(edge > 0)  # not dropped
    assert np.all((edge >= 1.0) & (edge <= 3.0))
    assert np.mean((edge > 1.01) & (edge < 2.99)) > 0.95  # interpolated, not either side
    away = np.delete(fly, [W // 2 - 1, W // 2], axis=1)
    assert set(np.unique(away)) == {1.0, 3.0}  # only at the jump
    holes = apply_d4xx_noise(depth, np.random.default_rng(4), _model(edge_px=1, flying_rate=0.0))
    assert np.all(holes[:, W // 2 - 1:W // 2 + 1] == 0)  # flying_rate 0: the old holes
    half = apply_d4xx_noise(depth, np.random.default_rng(4), _model(edge_px=1, flying_rate=0.5))
    assert 0.4 < np.mean(half[:, W // 2 - 1:W // 2 + 1] > 0) < 0.6


def test_holes_are_connected_blobs_of_the_stated_fraction() -> None:
    noisy = apply_d4xx_noise(_plane(1.5), np.random.default_rng(5),
                             _model(hole_fraction=0.08, hole_size_px=14.0))
    missing = noisy == 0
    assert abs(missing.mean() - 0.08) < 0.002
    n, _, stats, _ = cv2.connectedComponentsWithStats(missing.astype(np.uint8), connectivity=8)
    assert n - 1 < missing.sum() / 50  # blobs, not scattered pixels
    assert np.median(stats[1:, cv2.CC_STAT_AREA]) >= 10


def test_far_pixels_read_garbage_up_to_the_16_bit_maximum() -> None:
    model = _model(far_rate=0.01, far_min_m=2.0, quantum_m=0.001)
    far = apply_d4xx_noise(_plane(5.0), np.random.default_rng(6), model)
    garbage = far > model.max_range_m
    assert 0.008 < garbage.mean() < 0.012
    assert far.max() <= 65.535 and np.all(np.round(far / 0.001) <= 65535)
    assert np.all(far[~garbage] == 5.0)
    near = apply_d4xx_noise(_plane(1.5), np.random.default_rng(6), model)
    assert near.max() == 1.5  # only truly far pixels
    # the range limits still drop what lies outside
    out = apply_d4xx_noise(np.concatenate([_plane(0.2)[:H // 2], _plane(12.0)[H // 2:]]),
                           np.random.default_rng(6), _model())
    assert np.all(out == 0)


def test_deterministic_for_a_given_rng_and_keeps_missing_input_missing() -> None:
    depth = _plane(1.5)
    depth[100:140, 300:400] = 2.5
    depth[0:10] = 0.0
    depth[10:20] = np.nan
    a = apply_d4xx_noise(depth, np.random.default_rng(7))
    b = apply_d4xx_noise(depth, np.random.default_rng(7))
    c = apply_d4xx_noise(depth, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.all(a[:20] == 0)
    assert np.isnan(apply_d4xx_noise(depth, np.random.default_rng(7), missing=np.nan)[:20]).all()
    # the defaults: ~15 % of a 1.5 m plane missing (bands, blobs, dropouts), as real frames
    assert 0.10 < np.mean(a[20:] == 0) < 0.20


def test_a_848x480_frame_takes_well_under_50_ms() -> None:
    depth = _plane(1.5)
    depth[:, 500:] = 2.5
    rng = np.random.default_rng(9)
    apply_d4xx_noise(depth, rng, focal_px=447.0)
    best = min(_timed(depth, rng) for _ in range(5))
    assert best < 0.05, best


def _timed(depth: np.ndarray, rng: np.random.Generator) -> float:
    t0 = time.perf_counter()
    apply_d4xx_noise(depth, rng, focal_px=447.0)
    return time.perf_counter() - t0
