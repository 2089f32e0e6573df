"""Pascal VOC XML: LabelImg / CVAT conventions, hostile XML, every bad-input case."""

from __future__ import annotations

import builtins
import io
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from negobs.labels.types import Annotation, Box
from negobs.labels.voc import format_voc, parse_xml, read_voc, write_voc

CLASSES = ["pothole", "curb"]


def voc(objects: str = "", *, size: str | None = "<width>400</width><height>200</height>"
        "<depth>3</depth>", head: str = "<filename>a.jpg</filename>") -> str:
    size_el = "" if size is None else f"<size>{size}</size>"
    return f"<annotation>\n{head}\n{size_el}\n{objects}\n</annotation>\n"


def obj(xmin="11", ymin="21", xmax="100", ymax="150", name="pothole", extra="") -> str:
    return (f"<object>\n<name>{name}</name>{extra}\n<bndbox>\n<xmin>{xmin}</xmin>"
            f"<ymin>{ymin}</ymin>\n<xmax>{xmax}</xmax><ymax>{ymax}</ymax>\n</bndbox>\n</object>")


def read(tmp_path, text: str, **kw):
    path = tmp_path / "a.xml"
    path.write_text(text, encoding="utf-8")
    return read_voc(path, class_names=CLASSES, **kw)


def codes(problems) -> list[str]:
    return [p.code for p in problems]


def test_labelimg_integers_are_one_based_inclusive(tmp_path):
    ann, problems = read(tmp_path, voc(obj() + obj("1", "1", "400", "200", name="curb",
                                                  extra="<pose>Left</pose><truncated>1"
                                                        "</truncated><difficult>1</difficult>")))
    assert problems == []
    assert (ann.width, ann.height) == (400, 200)
    a, b = ann.boxes
    assert a.xyxy() == (10.0, 20.0, 100.0, 150.0) and a.cls == 0
    assert not a.difficult and not a.truncated
    assert b.xyxy() == (0.0, 0.0, 400.0, 200.0) and b.cls == 1
    assert b.difficult and b.truncated


def test_cvat_floats_are_continuous(tmp_path):
    ann, problems = read(tmp_path, voc(obj("12.34", "20.5", "100.0", "150.25")))
    assert problems == []
    assert ann.boxes[0].xyxy() == pytest.approx((12.34, 20.5, 100.0, 150.25))


def test_declared_size_is_the_annotation_size_and_is_checked(tmp_path):
    ann, problems = read(tmp_path, voc(obj()), image_size=(400, 200))
    assert problems == [] and (ann.width, ann.height) == (400, 200)
    ann, problems = read(tmp_path, voc(obj()), image_size=(800, 400))
    assert codes(problems) == ["voc-size-mismatch"]
    assert (ann.width, ann.height) == (400, 200)
    _, problems = read(tmp_path, voc(obj()), image_size=(200, 400))
    assert codes(problems) == ["voc-size-mismatch"] and "EXIF" in problems[0].message


@pytest.mark.parametrize(
    ("text", "code"),
    [
        (voc(obj(), size=None), "voc-missing-size"),
        (voc(obj(), size="<width>400</width>"), "voc-missing-size"),
        (voc(obj(), size="<width>abc</width><height>200</height>"), "voc-bad-size"),
        (voc(obj(), size="<width>0</width><height>200</height>"), "voc-bad-size"),
        (voc("<object><name>pothole</name></object>"), "voc-missing-bndbox"),
        (voc("<object><name>pothole</name><bndbox><xmin>1</xmin><ymin>1</ymin>"
             "<xmax>5</xmax></bndbox></object>"), "voc-missing-bndbox"),
        (voc(obj(xmin="100", xmax="100")), "voc-empty-box"),
        (voc(obj(xmin="120", xmax="100")), "voc-empty-box"),
        (voc(obj(ymin="150", ymax="20")), "voc-empty-box"),
        (voc(obj(xmax="420")), "voc-outside-image"),
        (voc(obj(ymin="-5")), "voc-outside-image"),
        (voc(obj(xmin="401", xmax="401.5")), "voc-outside-image"),  # nothing inside
        (voc(obj(name="cat")), "voc-unknown-class"),
        (voc("<object><bndbox/></object>"), "voc-missing-name"),
        (voc(obj(xmin="1O")), "voc-not-a-number"),
        (voc(obj(ymax="")), "voc-not-a-number"),
        (voc(obj(xmin="nan")), "voc-not-finite"),
        (voc(obj(xmax="inf")), "voc-not-finite"),
        ("<annotation><size><width>4</width></annotation>", "voc-malformed"),
        ("not xml at all", "voc-malformed"),
        ("<html><body/></html>", "voc-wrong-root"),
    ],
)
def test_each_bad_case_has_its_own_code(tmp_path, text, code):
    ann, problems = read(tmp_path, text)
    assert code in codes(problems), problems
    problem = next(p for p in problems if p.code == code)
    assert problem.severity == "error" and problem.file.endswith("a.xml")


def test_problems_name_the_line(tmp_path):
    text = voc(obj() + "\n\n" + obj(name="cat"))
    _, problems = read(tmp_path, text)
    (problem,) = problems
    assert problem.code == "voc-unknown-class"
    assert problem.line == text.splitlines().index("<object>", 5) + 2  # the <name> line
    _, problems = read(tmp_path, "<annotation>\n<size>\n</annotation>")
    assert problems[0].code == "voc-malformed" and problems[0].line == 3


def test_a_bad_object_is_dropped_the_rest_kept(tmp_path):
    ann, problems = read(tmp_path, voc(obj() + obj(xmin="nan") + obj("200", "1", "300", "50")))
    assert codes(problems) == ["voc-not-finite"]
    assert len(ann.boxes) == 2


def test_missing_size_uses_the_image_size_or_gives_none(tmp_path):
    ann, problems = read(tmp_path, voc(obj(), size=None))
    assert ann is None and codes(problems) == ["voc-missing-size"]
    ann, problems = read(tmp_path, voc(obj(), size=None), image_size=(400, 200))
    assert ann is not None and (ann.width, ann.height) == (400, 200)
    assert codes(problems) == ["voc-missing-size"]


def test_duplicates_and_bad_flags_are_warnings(tmp_path):
    ann, problems = read(tmp_path, voc(obj() + obj(extra="<difficult>maybe</difficult>")))
    assert sorted(codes(problems)) == ["voc-duplicate"]
    ann, problems = read(tmp_path, voc(obj(extra="<difficult>maybe</difficult>")))
    assert codes(problems) == ["voc-bad-flag"] and problems[0].severity == "warning"
    assert ann.boxes[0].difficult is False


class _OpenSpy:
    """Record every file opened through Python while active."""

    def __init__(self, monkeypatch):
        self.paths: list[str] = []
        real_open, real_os_open, real_io_open = builtins.open, os.open, io.open

        def spy_open(file, *a, **k):
            self.paths.append(str(file))
            return real_open(file, *a, **k)

        def spy_os_open(file, *a, **k):
            self.paths.append(str(file))
            return real_os_open(file, *a, **k)

        def spy_io_open(file, *a, **k):
            self.paths.append(str(file))
            return real_io_open(file, *a, **k)

        monkeypatch.setattr(builtins, "open", spy_open)
        monkeypatch.setattr(io, "open", spy_io_open)
        monkeypatch.setattr(os, "open", spy_os_open)


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol1 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol2 "&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<annotation><filename>&lol9;</filename><size><width>4</width><height>4</height></size>
</annotation>
"""


def test_billion_laughs_is_refused_not_expanded(tmp_path):
    ann, problems = read(tmp_path, BILLION_LAUGHS)
    assert ann is None
    assert codes(problems) == ["voc-xml-forbidden"]
    assert "refused" in problems[0].message and "entity" in problems[0].message
    assert len(problems[0].message) < 400


def test_external_entity_is_refused_and_its_file_never_read(tmp_path, monkeypatch):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-CONTENT")
    text = (f'<?xml version="1.0"?>\n<!DOCTYPE a [<!ENTITY xxe SYSTEM "file://{secret}">]>\n'
            + voc(obj(name="&xxe;")))
    label = tmp_path / "a.xml"
    label.write_text(text)
    spy = _OpenSpy(monkeypatch)
    ann, problems = read_voc(label, class_names=CLASSES)
    monkeypatch.undo()
    assert ann is None and codes(problems) == ["voc-xml-forbidden"]
    assert "external entity" in problems[0].message
    assert "TOP-SECRET-CONTENT" not in str(problems)
    assert spy.paths == [str(label)]


def test_filename_and_path_pointing_elsewhere_are_warnings_never_opened(tmp_path, monkeypatch):
    other = tmp_path / "other.jpg"
    other.write_bytes(b"not read")
    head = f"<filename>other.jpg</filename><path>{other}</path>"
    label = tmp_path / "a.xml"
    label.write_text(voc(obj(), head=head))
    spy = _OpenSpy(monkeypatch)
    ann, problems = read_voc(label, class_names=CLASSES, image="a.jpg")
    monkeypatch.undo()
    assert sorted(codes(problems)) == ["voc-filename-mismatch", "voc-path-mismatch"]
    assert all(p.severity == "warning" for p in problems)
    assert spy.paths == [str(label)]
    assert len(ann.boxes) == 1
    # the same folder elsewhere (LabelImg's absolute path) with the right name is fine
    label.write_text(voc(obj(), head="<filename>a.jpg</filename>"
                                      "<path>C:\\Users\\x\\data\\a.jpg</path>"))
    _, problems = read_voc(label, class_names=CLASSES, image="a.jpg")
    assert problems == []


def test_format_is_labelimg_style_and_reads_back(tmp_path):
    ann = Annotation("a.jpg", 400, 200, [Box(10.3, 20, 100.6, 150, 1, difficult=True),
                                         Box(0, 0, 400, 200, 0, truncated=True),
                                         Box(50.2, 50.2, 50.9, 50.9, 0)])
    text = format_voc(ann, CLASSES)
    assert "<xmin>11</xmin>" in text and "<xmax>101</xmax>" in text
    assert "<name>curb</name>" in text and "<difficult>1</difficult>" in text
    path = write_voc(ann, tmp_path / "o" / "a.xml", CLASSES)
    back, problems = read_voc(path, class_names=CLASSES, image_size=(400, 200))
    assert problems == []
    assert back.boxes[0].xyxy() == (10.0, 20.0, 101.0, 150.0)
    assert back.boxes[0].difficult and back.boxes[1].truncated
    assert back.boxes[2].width >= 1  # a sub-pixel box stays a valid VOC box


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=300))
def test_never_raises_on_arbitrary_bytes(data):
    root, _, problems = parse_xml(data, "x.xml")
    assert (root is None) == bool(problems)


from conftest import REAL_PHOTOS as REAL  # noqa: E402


@pytest.mark.skipif(not REAL.is_dir(), reason="real pothole dataset not present")
def test_real_labelimg_files_read_cleanly():
    files = sorted((REAL / "labels").glob("*.xml"))[:60]
    assert files
    for path in files:
        ann, problems = read_voc(path, class_names=["pothole"])
        assert ann is not None, problems
        assert not [p for p in problems if p.severity == "error"], problems
        for b in ann.boxes:
            assert 0 <= b.x0 < b.x1 <= ann.width and 0 <= b.y0 < b.y1 <= ann.height


coord_text = st.one_of(
    st.integers(-5, 420).map(str),
    st.floats(-5, 420, allow_nan=False).map(lambda v: f"{v:.2f}"),
    st.sampled_from(["", "nan", "inf", "1e3", "x", " 12 ", "0x10", "401.5"]),
)


@settings(max_examples=200, deadline=None)
@given(coords=st.lists(st.tuples(coord_text, coord_text, coord_text, coord_text), max_size=4),
       size=st.tuples(st.sampled_from(["400", "0", "-1", "abc", "400.0", ""]),
                      st.sampled_from(["200", "200.5", "1e9"])))
def test_structured_fuzz_never_raises_and_boxes_are_inside(tmp_path_factory, coords, size):
    objects = "".join(obj(*c) for c in coords)
    text = voc(objects, size=f"<width>{size[0]}</width><height>{size[1]}</height>")
    path = tmp_path_factory.mktemp("fuzz") / "a.xml"
    path.write_text(text)
    ann, problems = read_voc(path, class_names=CLASSES, image_size=(400, 200))
    if ann is not None:
        for b in ann.boxes:
            assert 0 <= b.x0 < b.x1 <= ann.width and 0 <= b.y0 < b.y1 <= ann.height
    assert all(p.severity in ("error", "warning") for p in problems)
