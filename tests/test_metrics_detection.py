"""Detection metrics: counts on hand-made boxes, our AP against pycocotools, PR curve, plots."""

from __future__ import annotations

import json

import numpy as np
import pytest

from negobs.labels.types import Annotation, Box
from negobs.pipeline.metrics import (
    COCO_IOU_THRESHOLDS,
    average_precision,
    coco_ap,
    darknet_counts,
    evaluate_detections,
    plot_pr_curve,
    precision_recall_curve,
    to_coco_results,
)

NAMES = ["pothole"]


def det(*rows: tuple[float, ...]) -> np.ndarray:
    return np.array(rows, dtype=np.float32).reshape(-1, 6)


def one_image(*boxes: Box) -> list[Annotation]:
    return [Annotation("a.jpg", 400, 300, list(boxes))]


# --------------------------------------------------------------------------- counts


def test_counts_known_answer() -> None:
    gt = one_image(Box(0, 0, 100, 100), Box(200, 100, 300, 200))
    preds = [det(
        (0, 0, 100, 100, 0.9, 0),  # TP (IoU 1)
        (5, 0, 105, 100, 0.8, 0),  # duplicate of the first: FP
        (200, 100, 300, 160, 0.7, 0),  # IoU 0.6 < 0.7: FP
        (300, 250, 350, 290, 0.1, 0),  # below conf 0.25: ignored
    )]
    c = darknet_counts(gt, preds, iou_threshold=0.70, conf_threshold=0.25)
    assert (c["tp"], c["fp"], c["fn"]) == (1, 2, 1)
    assert c["precision"] == pytest.approx(1 / 3)
    assert c["recall"] == pytest.approx(0.5)
    assert c["f1"] == pytest.approx(2 * (1 / 3) * 0.5 / (1 / 3 + 0.5))
    # at IoU 0.5 the 0.6-overlap box becomes a TP
    c50 = darknet_counts(gt, preds, iou_threshold=0.5, conf_threshold=0.25)
    assert (c50["tp"], c50["fp"], c50["fn"]) == (2, 1, 0)
    # at conf 0.75 only the best box is kept
    c75 = darknet_counts(gt, preds, iou_threshold=0.7, conf_threshold=0.75)
    assert (c75["tp"], c75["fp"], c75["fn"]) == (1, 1, 1)


def test_counts_class_must_match_and_higher_score_wins() -> None:
    gt = one_image(Box(0, 0, 100, 100, cls=1))
    wrong_class = [det((0, 0, 100, 100, 0.9, 0))]
    c = darknet_counts(gt, wrong_class)
    assert (c["tp"], c["fp"], c["fn"]) == (0, 1, 1)
    # the higher-scoring of two overlapping detections gets the box, whatever the row order
    two = [det((2, 2, 100, 100, 0.3, 1), (0, 0, 100, 100, 0.95, 1))]
    c = darknet_counts(gt, two, iou_threshold=0.9)
    assert (c["tp"], c["fp"], c["fn"]) == (1, 1, 0)


def test_counts_darknet_rule_does_not_fall_back() -> None:
    # A at x 0..100, B at x 20..120 (IoU A-B 0.67). d1 = A exactly; d2 is nearer A than B.
    gt = one_image(Box(0, 0, 100, 100), Box(20, 0, 120, 100))
    preds = [det((0, 0, 100, 100, 0.9, 0), (8, 0, 108, 100, 0.8, 0))]
    # IoU(d2, A) = 92/108 = 0.85, IoU(d2, B) = 88/112 = 0.79
    coco = darknet_counts(gt, preds, iou_threshold=0.7)
    assert (coco["tp"], coco["fp"], coco["fn"]) == (2, 0, 0)  # d2 takes B, the best free box
    dn = darknet_counts(gt, preds, iou_threshold=0.7, rule="darknet")
    assert (dn["tp"], dn["fp"], dn["fn"]) == (1, 1, 1)  # d2 wants A, taken: FP
    # Darknet's thresholds are strict: a score equal to the threshold is dropped
    at = [det((0, 0, 100, 100, 0.5, 0))]
    assert darknet_counts(gt, at, conf_threshold=0.5)["tp"] == 1
    assert darknet_counts(gt, at, conf_threshold=0.5, rule="darknet")["tp"] == 0
    with pytest.raises(ValueError, match="matching rule"):
        darknet_counts(gt, preds, rule="voc")


def test_counts_empty_predictions_and_mapping_input() -> None:
    gt = [Annotation("a.jpg", 100, 100, [Box(0, 0, 10, 10)]), Annotation("b.jpg", 100, 100, [])]
    c = darknet_counts(gt, {})
    assert (c["tp"], c["fp"], c["fn"], c["precision"], c["recall"]) == (0, 0, 1, 0.0, 0.0)
    c = darknet_counts(gt, {"b.jpg": det((0, 0, 10, 10, 0.9, 0))})
    assert (c["tp"], c["fp"], c["fn"]) == (0, 1, 1)
    with pytest.raises(ValueError, match="not in the ground truth"):
        darknet_counts(gt, {"c.jpg": det()})
    with pytest.raises(ValueError, match="2 annotated images"):
        darknet_counts(gt, [det()])


# --------------------------------------------------------------------------- AP


def test_ap_known_answer() -> None:
    gt = one_image(Box(0, 0, 100, 100), Box(200, 100, 300, 200))
    perfect = [det((0, 0, 100, 100, 0.9, 0), (200, 100, 300, 200, 0.8, 0))]
    assert average_precision(gt, perfect, 0.5) == pytest.approx(1.0)
    # one FP ranked first, then both TPs: precision 1/2 at recall .5, 2/3 at recall 1
    fp_first = [det((300, 0, 350, 50, 0.95, 0), (0, 0, 100, 100, 0.9, 0),
                    (200, 100, 300, 200, 0.8, 0))]
    assert average_precision(gt, fp_first, 0.5) == pytest.approx(2 / 3)
    assert average_precision(gt, fp_first, 0.5, method="all_point") == pytest.approx(2 / 3)
    # only half the boxes found, at precision 1: COCO gives 51/101, all-point 0.5
    half = [det((0, 0, 100, 100, 0.9, 0))]
    assert average_precision(gt, half, 0.5) == pytest.approx(51 / 101)
    assert average_precision(gt, half, 0.5, method="all_point") == pytest.approx(0.5)
    assert np.isnan(average_precision(one_image(), half, 0.5))


def random_case(rng: np.random.Generator, classes: int) -> tuple[list[Annotation], list]:
    gt, preds = [], []
    for i in range(int(rng.integers(3, 12))):
        w, h = int(rng.integers(200, 700)), int(rng.integers(200, 700))
        boxes, rows = [], []
        for _ in range(int(rng.integers(0, 6))):
            x0, y0 = rng.uniform(0, w - 40), rng.uniform(0, h - 40)
            bw, bh = rng.uniform(10, w - x0), rng.uniform(10, h - y0)
            c = int(rng.integers(0, classes))
            boxes.append(Box(x0, y0, x0 + bw, y0 + bh, cls=c))
            if rng.random() < 0.8:  # a detection near the box, jittered
                j = rng.normal(0, 0.12, 4) * [bw, bh, bw, bh]
                rows.append([x0 + j[0], y0 + j[1], x0 + bw + j[2], y0 + bh + j[3],
                             rng.random(), c if rng.random() < 0.9 else (c + 1) % classes])
        for _ in range(int(rng.integers(0, 5))):  # false positives
            x0, y0 = rng.uniform(0, w - 20), rng.uniform(0, h - 20)
            rows.append([x0, y0, x0 + rng.uniform(5, 100), y0 + rng.uniform(5, 100),
                         rng.random() * 0.7, int(rng.integers(0, classes))])
        gt.append(Annotation(f"img{i}.jpg", w, h, boxes))
        arr = np.array(rows, dtype=np.float32).reshape(-1, 6)
        preds.append(arr[rng.permutation(len(arr))])
    return gt, preds


@pytest.mark.parametrize("seed", range(8))
def test_our_ap_equals_pycocotools(seed: int) -> None:
    rng = np.random.default_rng(seed)
    classes = 1 if seed < 5 else 3
    names = [f"c{i}" for i in range(classes)]
    gt, preds = random_case(rng, classes)
    if not any(a.boxes for a in gt):
        gt[0].boxes.append(Box(1, 1, 50, 50))
    ref = coco_ap(gt, preds, names)
    ours = {t: average_precision(gt, preds, float(t)) for t in COCO_IOU_THRESHOLDS}
    assert ours[COCO_IOU_THRESHOLDS[0]] == pytest.approx(ref["ap50"], abs=1e-6)
    assert ours[COCO_IOU_THRESHOLDS[4]] == pytest.approx(ref["ap70"], abs=1e-6)
    assert ours[COCO_IOU_THRESHOLDS[5]] == pytest.approx(ref["ap75"], abs=1e-6)
    assert np.mean(list(ours.values())) == pytest.approx(ref["ap"], abs=1e-6)
    assert 0 < ref["ap50"] <= 1  # the case is not trivial


def test_ap_caps_at_100_detections_per_image_like_coco() -> None:
    rng = np.random.default_rng(1)
    gt = [Annotation("a.jpg", 1000, 1000, [Box(0, 0, 50, 50)])]
    junk = [[x, 500, x + 20, 520, 0.9 + 0.0001 * i, 0]
            for i, x in enumerate(rng.uniform(0, 900, 120))]
    preds = [np.array([*junk, [0, 0, 50, 50, 0.5, 0]], dtype=np.float32)]
    ref = coco_ap(gt, preds, NAMES)
    assert ref["ap50"] == 0.0  # the true box ranks 121st: COCO drops it
    assert average_precision(gt, preds, 0.5) == pytest.approx(ref["ap50"], abs=1e-9)
    assert average_precision(gt, preds, 0.5, max_detections=None) > 0


def test_coco_ap_empty_predictions_and_no_ground_truth() -> None:
    gt = one_image(Box(0, 0, 10, 10))
    assert coco_ap(gt, [det()], NAMES)["ap50"] == 0.0
    assert coco_ap(gt, {}, NAMES)["ap"] == 0.0
    assert coco_ap(one_image(), [det((0, 0, 5, 5, 0.5, 0))], NAMES)["ap"] is None


def test_coco_ap_prints_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    gt = one_image(Box(0, 0, 10, 10))
    coco_ap(gt, [det((0, 0, 10, 10, 0.9, 0))], NAMES)
    captured = capsys.readouterr()
    assert captured.out == ""


# --------------------------------------------------------------------------- other outputs


def test_to_coco_results() -> None:
    res = to_coco_results([det((10, 20, 40, 60, 0.5, 0)), det()], [7, 8])
    assert res == [{"image_id": 7, "category_id": 1, "bbox": [10.0, 20.0, 30.0, 40.0],
                    "score": 0.5}]
    with pytest.raises(ValueError, match="shape"):
        to_coco_results([np.zeros((2, 5))], [1])


def test_pr_curve_and_plot(tmp_path) -> None:
    gt = one_image(Box(0, 0, 100, 100), Box(200, 100, 300, 200))
    preds = [det((300, 0, 350, 50, 0.95, 0), (0, 0, 100, 100, 0.9, 0),
                 (200, 100, 300, 200, 0.8, 0))]
    curve = precision_recall_curve(gt, preds, 0.5)
    np.testing.assert_allclose(curve.precision, [0, 0.5, 2 / 3])
    np.testing.assert_allclose(curve.recall, [0, 0.5, 1.0])
    np.testing.assert_allclose(curve.scores, [0.95, 0.9, 0.8], rtol=1e-6)
    out = plot_pr_curve({"model": curve}, tmp_path / "pr" / "curve.png", title="t")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list((tmp_path / "pr").glob(".*"))  # no temp file left behind


def test_evaluate_detections_is_json_ready() -> None:
    gt = one_image(Box(0, 0, 100, 100), Box(200, 100, 300, 200))
    preds = [det((0, 0, 100, 100, 0.9, 0), (200, 100, 300, 160, 0.5, 0))]  # IoU 1 and 0.6
    m = evaluate_detections(gt, preds, NAMES)
    json.dumps(m, allow_nan=False)
    assert m["images"] == 1 and m["boxes"] == 2 and m["detections"] == 2
    assert m["conf25"]["tp"] == 1 and m["conf25"]["fp"] == 1 and m["conf25"]["fn"] == 1
    assert m["conf60"]["tp"] == 1 and m["conf60"]["fp"] == 0 and m["conf60"]["fn"] == 1
    assert m["ap_iou"] == pytest.approx(m["coco"]["ap70"], abs=1e-6)
    assert m["coco"]["ap50"] == pytest.approx(1.0)
