"""COCO JSON and the yolo -> voc -> coco -> yolo round trip (hypothesis)."""

from __future__ import annotations

import copy
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from negobs.core.errors import InputError
from negobs.labels.coco import from_coco, to_coco
from negobs.labels.types import Annotation, Box
from negobs.labels.voc import format_voc, read_voc
from negobs.labels.yolo import format_yolo, parse_yolo

CLASSES = ["pothole", "curb", "ramp"]


def sample() -> list[Annotation]:
    return [
        Annotation("a.jpg", 400, 200, [Box(10, 20, 110, 70, 0), Box(0, 0, 5.5, 7, 2,
                                                                    difficult=True)]),
        Annotation("bg.jpg", 320, 240, []),
    ]


def test_to_coco_layout():
    coco = to_coco(sample(), CLASSES)
    assert coco["categories"] == [
        {"id": 1, "name": "pothole", "supercategory": "negative_obstacle"},
        {"id": 2, "name": "curb", "supercategory": "negative_obstacle"},
        {"id": 3, "name": "ramp", "supercategory": "negative_obstacle"},
    ]
    assert coco["images"] == [{"id": 1, "file_name": "a.jpg", "width": 400, "height": 200},
                              {"id": 2, "file_name": "bg.jpg", "width": 320, "height": 240}]
    a, b = coco["annotations"]
    assert a["bbox"] == [10.0, 20.0, 100.0, 50.0] and a["area"] == 5000.0
    assert a["iscrowd"] == 0 and a["category_id"] == 1 and a["image_id"] == 1 and a["id"] == 1
    assert b["category_id"] == 3 and b["attributes"]["difficult"] is True
    json.dumps(coco, allow_nan=False)
    coco = to_coco(sample(), CLASSES, image_ids=[7, 9])
    assert [i["id"] for i in coco["images"]] == [7, 9]
    assert coco["annotations"][0]["image_id"] == 7


def test_pycocotools_reads_it_and_scores_a_perfect_prediction(capsys):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    gt = COCO()
    gt.dataset = to_coco(sample(), CLASSES)
    gt.createIndex()
    dets = [dict(a, score=1.0) for a in gt.dataset["annotations"]]
    ev = COCOeval(gt, gt.loadRes(copy.deepcopy(dets)), "bbox")
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert ev.stats[1] == pytest.approx(1.0)  # AP@0.5


def test_from_coco_inverts_to_coco():
    anns, names = from_coco(to_coco(sample(), CLASSES))
    assert names == CLASSES
    assert [(a.image, a.width, a.height) for a in anns] == [("a.jpg", 400, 200),
                                                            ("bg.jpg", 320, 240)]
    assert anns[0].boxes == sample()[0].boxes and anns[1].boxes == []


def test_from_coco_maps_sparse_categories_and_crowd():
    coco = to_coco(sample(), CLASSES)
    coco["categories"] = [{"id": 10, "name": "curb"}, {"id": 5, "name": "pothole"}]
    coco["annotations"][0]["category_id"] = 10
    coco["annotations"][1]["category_id"] = 5
    coco["annotations"][0]["iscrowd"] = 1
    del coco["annotations"][1]["attributes"]
    anns, names = from_coco(coco)
    assert names == ["pothole", "curb"]
    assert [b.cls for b in anns[0].boxes] == [1, 0]
    assert anns[0].boxes[0].difficult and not anns[0].boxes[1].difficult


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda c: c.pop("images"), "images"),
        (lambda c: c["images"][0].pop("width"), "images[0]"),
        (lambda c: c["images"][0].update(width="400"), "images[0]"),
        (lambda c: c["images"][1].update(id=1), "images[1]"),
        (lambda c: c["annotations"][0].update(image_id=99), "annotations[0]"),
        (lambda c: c["annotations"][0].update(category_id=99), "annotations[0]"),
        (lambda c: c["annotations"][0].update(bbox=[1, 2, 3]), "annotations[0]"),
        (lambda c: c["annotations"][0].update(bbox=[1, 2, float("nan"), 3]), "annotations[0]"),
        (lambda c: c["annotations"][0].update(bbox=[1, 2, 0, 3]), "annotations[0]"),
        (lambda c: c["categories"].append({"id": 1, "name": "x"}), "categories[3]"),
    ],
)
def test_from_coco_rejects_malformed_input_naming_the_field(mutate, field):
    coco = to_coco(sample(), CLASSES)
    mutate(coco)
    with pytest.raises(InputError) as err:
        from_coco(coco)
    assert err.value.field == field


@st.composite
def annotations(draw):
    w = draw(st.integers(16, 2000))
    h = draw(st.integers(16, 2000))
    boxes = []
    for _ in range(draw(st.integers(0, 6))):
        x0 = draw(st.floats(0, w - 4))
        y0 = draw(st.floats(0, h - 4))
        x1 = draw(st.floats(x0 + 4, w))
        y1 = draw(st.floats(y0 + 4, h))
        boxes.append(Box(x0, y0, x1, y1, draw(st.integers(0, len(CLASSES) - 1))))
    # distinct even at VOC's integer precision (duplicates are dropped, by design)
    kept: list[Box] = []
    for b in boxes:
        if all(max(abs(u - v) for u, v in zip(b.xyxy(), k.xyxy(), strict=True)) > 1.5
               for k in kept if k.cls == b.cls):
            kept.append(b)
    return Annotation("img.jpg", w, h, kept)


def assert_boxes_close(a: Annotation, b: Annotation, tol: float) -> None:
    assert (a.width, a.height) == (b.width, b.height)
    assert len(a.boxes) == len(b.boxes)
    for p, q in zip(a.boxes, b.boxes, strict=True):
        assert p.cls == q.cls
        assert max(abs(u - v) for u, v in zip(p.xyxy(), q.xyxy(), strict=True)) <= tol, (p, q)


@settings(max_examples=150, deadline=None)
@given(annotations())
def test_yolo_roundtrip_within_six_decimals(ann):
    boxes, problems = parse_yolo(format_yolo(ann), ann.width, ann.height, num_classes=3)
    assert problems == []
    tol = 1e-6 * max(ann.width, ann.height) + 1e-9
    assert_boxes_close(ann, Annotation(ann.image, ann.width, ann.height, boxes), tol)


@settings(max_examples=150, deadline=None)
@given(annotations())
def test_yolo_voc_coco_yolo_roundtrip_within_format_precision(tmp_path_factory, ann):
    tmp = tmp_path_factory.mktemp("rt")
    # yolo
    boxes, problems = parse_yolo(format_yolo(ann), ann.width, ann.height, num_classes=3)
    assert problems == []
    from_yolo = Annotation(ann.image, ann.width, ann.height, boxes)
    # -> voc (integers: half a pixel per edge)
    (tmp / "img.xml").write_text(format_voc(from_yolo, CLASSES))
    from_voc, problems = read_voc(tmp / "img.xml", class_names=CLASSES,
                                  image_size=(ann.width, ann.height))
    assert problems == []
    assert all(float(v).is_integer() for b in from_voc.boxes for v in b.xyxy())
    # -> coco (exact) -> yolo
    (from_coco_ann,), names = from_coco(json.loads(json.dumps(to_coco([from_voc], CLASSES))))
    assert names == CLASSES
    assert from_coco_ann.boxes == from_voc.boxes
    boxes, problems = parse_yolo(format_yolo(from_coco_ann), ann.width, ann.height,
                                 num_classes=3)
    assert problems == []
    final = Annotation(ann.image, ann.width, ann.height, boxes)
    yolo_tol = 1e-6 * max(ann.width, ann.height)
    assert_boxes_close(ann, final, 0.5 + 2 * yolo_tol + 1e-9)
    assert_boxes_close(from_voc, final, yolo_tol + 1e-9)


@settings(max_examples=150, deadline=None)
@given(annotations())
def test_yolo_and_voc_of_one_annotation_always_agree(tmp_path_factory, ann):
    from negobs.labels.validate import compare_annotations

    tmp = tmp_path_factory.mktemp("agree")
    boxes, _ = parse_yolo(format_yolo(ann), ann.width, ann.height, num_classes=3)
    (tmp / "img.xml").write_text(format_voc(ann, CLASSES))
    from_voc, problems = read_voc(tmp / "img.xml", class_names=CLASSES,
                                  image_size=(ann.width, ann.height))
    assert problems == []
    from_yolo = Annotation(ann.image, ann.width, ann.height, boxes)
    assert compare_annotations(from_yolo, from_voc, yolo_file="img.txt",
                               voc_file="img.xml") == []


def test_with_provenance_fills_info_and_one_licence_entry_per_licence_used(tmp_path):
    from pycocotools.coco import COCO

    from negobs.labels.coco import with_provenance

    anns = [*sample(), Annotation("c.jpg", 10, 10, [])]
    coco = to_coco(anns, CLASSES)
    info = {"description": "release 2.0.0", "version": "2.0.0", "date_created": "2026-01-02",
            "contributor": "alice, bob"}
    out = with_provenance(coco, info, {"a.jpg": "CC-BY-4.0", "bg.jpg": "CC0-1.0"},
                          lambda name: f"url:{name}" if name != "unknown" else "")
    assert out["info"] == info and coco["licenses"] == [] and "license" not in coco["images"][0]
    assert out["licenses"] == [{"id": 1, "name": "CC-BY-4.0", "url": "url:CC-BY-4.0"},
                               {"id": 2, "name": "CC0-1.0", "url": "url:CC0-1.0"},
                               {"id": 3, "name": "unknown", "url": ""}]  # c.jpg: not given
    assert [img["license"] for img in out["images"]] == [1, 2, 3]
    (tmp_path / "c.json").write_text(json.dumps(out))
    loaded = COCO(str(tmp_path / "c.json"))  # pycocotools reads it as is
    assert loaded.dataset["licenses"][2]["name"] == "unknown"
    assert from_coco(out) == from_coco(coco)  # the labels are unchanged
