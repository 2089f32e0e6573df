"""YOLO Darknet labels: reading, every bad-input case, writing, classes.txt."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from negobs.core.errors import InputError
from negobs.labels.classes import read_classes, write_classes
from negobs.labels.types import Annotation, Box
from negobs.labels.yolo import _diagnose, format_yolo, parse_yolo, read_yolo, write_yolo

W, H = 400, 200


def read(tmp_path, text: str | bytes, *, num_classes: int | None = 1):
    path = tmp_path / "a.txt"
    if isinstance(text, str):
        path.write_text(text, encoding="utf-8", newline="")
    else:
        path.write_bytes(text)
    return read_yolo(path, W, H, num_classes=num_classes)


def codes(problems) -> list[str]:
    return [p.code for p in problems]


def test_reads_normalised_centre_format_to_pixel_xyxy(tmp_path):
    ann, problems = read(tmp_path, "0 0.5 0.25 0.5 0.1\n")
    assert problems == []
    assert ann.image == "a.jpg" and (ann.width, ann.height) == (W, H)
    (box,) = ann.boxes
    assert box.xyxy() == pytest.approx((100.0, 40.0, 300.0, 60.0))
    assert box.cls == 0


def test_crlf_trailing_spaces_tabs_blank_lines_and_bom_are_fine(tmp_path):
    text = "\ufeff0 0.5 0.5 0.2 0.2  \r\n\r\n   \r\n0\t0.25 0.25\t0.1 0.1\t\r\n\n"
    ann, problems = read(tmp_path, text)
    assert problems == []
    assert len(ann.boxes) == 2


def test_empty_file_is_a_background_image(tmp_path):
    ann, problems = read(tmp_path, "")
    assert problems == [] and ann is not None and ann.boxes == []
    ann, problems = read(tmp_path, "\n \r\n")
    assert problems == [] and ann.boxes == []


@pytest.mark.parametrize(
    ("line", "code"),
    [
        ("0 0.5 0.5 0.1", "yolo-field-count"),
        ("0 0.5 0.5 0.1 0.1 0.3", "yolo-field-count"),
        ("0 10 20 110 220 30 40", "yolo-field-count"),  # the thesis's wrong 7-field layout
        ("0 0.5 abc 0.1 0.1", "yolo-not-a-number"),
        ("0 0.5 0,5 0.1 0.1", "yolo-not-a-number"),
        ("0 0.5 0.5 1_0 0.1", "yolo-not-a-number"),
        ("pothole 0.5 0.5 0.1 0.1", "yolo-not-a-number"),
        ("0 nan 0.5 0.1 0.1", "yolo-not-finite"),
        ("0 0.5 0.5 inf 0.1", "yolo-not-finite"),
        ("0 0.5 0.5 0.1 -Infinity", "yolo-not-finite"),
        ("0.0 0.5 0.5 0.1 0.1", "yolo-class-not-integer"),
        ("1.5 0.5 0.5 0.1 0.1", "yolo-class-not-integer"),
        ("1 0.5 0.5 0.1 0.1", "yolo-class-out-of-range"),
        ("-1 0.5 0.5 0.1 0.1", "yolo-class-out-of-range"),
        ("0 -0.1 0.5 0.1 0.1", "yolo-negative"),
        ("0 0.5 0.5 -0.1 0.1", "yolo-negative"),
        ("0 0.5 0.5 0.1 -0.2", "yolo-negative"),
        ("0 1.5 0.5 0.1 0.1", "yolo-out-of-range"),
        ("0 200 100 40 20", "yolo-out-of-range"),  # pixels instead of normalised
        ("0 0.5 0.5 0 0.1", "yolo-zero-size"),
        ("0 0.5 0.5 0.1 0.0", "yolo-zero-size"),
        ("0 0.98 0.5 0.1 0.1", "yolo-box-outside"),
        ("0 0.5 0.02 0.1 0.1", "yolo-box-outside"),
    ],
)
def test_each_bad_line_has_its_own_code_and_names_the_line(tmp_path, line, code):
    ann, problems = read(tmp_path, f"0 0.5 0.5 0.2 0.2\n\n{line}\r\n")
    assert codes(problems) == [code]
    (problem,) = problems
    assert problem.line == 3 and problem.severity == "error"
    assert problem.file.endswith("a.txt")
    assert str(problem).startswith(f"{problem.file}:3: error:")
    assert len(ann.boxes) == 1  # the good line is kept, the bad one gives no box


def test_class_ids_are_unbounded_without_num_classes(tmp_path):
    ann, problems = read(tmp_path, "7 0.5 0.5 0.1 0.1\n", num_classes=None)
    assert problems == [] and ann.boxes[0].cls == 7


def test_tiny_spill_is_clipped_not_an_error(tmp_path):
    ann, problems = read(tmp_path, "0 0.95 0.5 0.10002 0.1\n")
    assert problems == []
    assert ann.boxes[0].x1 == pytest.approx(W)


def test_exact_duplicates_are_a_warning_and_dropped(tmp_path):
    ann, problems = read(tmp_path, "0 0.5 0.5 0.1 0.1\n0 0.3 0.3 0.1 0.1\n0 0.5 0.5 0.1 0.1\n")
    assert codes(problems) == ["yolo-duplicate"]
    assert problems[0].severity == "warning" and problems[0].line == 3
    assert "line 1" in problems[0].message
    assert len(ann.boxes) == 2


def test_unusable_files_give_none(tmp_path):
    ann, problems = read(tmp_path, b"\xff\xd8\xff\xe0 JFIF binary \x00\x81")
    assert ann is None and codes(problems) == ["yolo-not-text"]
    ann, problems = read_yolo(tmp_path / "missing.txt", W, H)
    assert ann is None and codes(problems) == ["yolo-unreadable"]
    ann, problems = read(tmp_path, "0 0.5 0.5 0.1 0.1\n" * 70_000)
    assert ann is None and codes(problems) == ["yolo-too-large"]


def test_format_and_write(tmp_path):
    ann = Annotation("x.jpg", W, H, [Box(100, 40, 300, 60, 0), Box(-5, 0, 10, 200.5, 2)])
    text = format_yolo(ann)
    assert text == "0 0.500000 0.250000 0.500000 0.100000\n2 0.012500 0.500000 0.025000 1.000000\n"
    path = write_yolo(ann, tmp_path / "out" / "x.txt")
    assert path.read_bytes() == text.encode()
    assert [p.name for p in path.parent.iterdir()] == ["x.txt"]  # no temp file left
    assert format_yolo(Annotation("bg.jpg", W, H, [])) == ""
    with pytest.raises(ValueError):
        format_yolo(Annotation("x.jpg", W, H, [Box(500, 0, 600, 10)]))


line_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.0, 1.0, 0.5, -0.0, 1.00005, 1.001, 1e-9, 0.99995, 5e-5, 2.0]),
)


@settings(max_examples=500, deadline=None)
@given(
    cls=st.one_of(st.integers(-2, 3), st.sampled_from(["0.0", "x", "+1", "01"])),
    values=st.lists(line_values, min_size=4, max_size=4),
)
def test_fast_path_agrees_with_full_diagnosis(cls, values):
    parts = [str(cls)] + [repr(v) for v in values]
    boxes, problems = parse_yolo(" ".join(parts), W, H, num_classes=2)
    expected = _diagnose(parts, "<yolo>", 1, 2, 1e-4)
    if expected is None:
        assert problems == [] and len(boxes) == 1
        b = boxes[0]
        assert 0 <= b.x0 < b.x1 <= W and 0 <= b.y0 < b.y1 <= H
    else:
        assert boxes == [] and codes(problems) == [expected.code]


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_never_raises_on_arbitrary_text(text):
    boxes, problems = parse_yolo(text, W, H, num_classes=1)
    for b in boxes:
        assert all(math.isfinite(v) for v in b.xyxy())


def test_classes_roundtrip_and_errors(tmp_path):
    path = write_classes(["pothole", "curb"], tmp_path / "classes.txt")
    assert path.read_text() == "pothole\ncurb\n"
    assert read_classes(path) == ["pothole", "curb"]
    (tmp_path / "crlf.txt").write_bytes(b"\xef\xbb\xbfpothole \r\ncurb\r\n\r\n")
    assert read_classes(tmp_path / "crlf.txt") == ["pothole", "curb"]
    for text, line in [("pothole\n\ncurb\n", 2), ("pothole\npothole\n", 2),
                       ("a b\n", 1)]:
        (tmp_path / "bad.txt").write_text(text)
        with pytest.raises(InputError) as err:
            read_classes(tmp_path / "bad.txt")
        assert err.value.line == line and "bad.txt" in str(err.value)
    (tmp_path / "empty.txt").write_text("")
    with pytest.raises(InputError):
        read_classes(tmp_path / "empty.txt")
    with pytest.raises(InputError):
        read_classes(tmp_path / "missing.txt")


def test_box_on_the_border_within_tolerance_is_an_error_not_an_empty_box(tmp_path):
    ann, problems = read(tmp_path, "0 0.5 1.00005 1.0 1e-09\n")
    assert codes(problems) == ["yolo-box-outside"] and ann.boxes == []


def test_unicode_whitespace_between_fields(tmp_path):
    ann, problems = read(tmp_path, "0\u30000.5 0.5 0.2 0.2\n")
    assert problems == [] and ann.boxes[0].xyxy() == pytest.approx((160, 80, 240, 120))


def test_a_width_that_rounds_to_no_area_is_refused_by_the_fast_path_too() -> None:
    parts = ["0", "1.0", "1.0", repr(9.055049293400225e-27), repr(9.055049293400225e-27)]
    boxes, problems = parse_yolo(" ".join(parts), W, H, num_classes=2)
    expected = _diagnose(parts, "<yolo>", 1, 2, 1e-4)
    assert expected is not None and boxes == [] and codes(problems) == [expected.code]
