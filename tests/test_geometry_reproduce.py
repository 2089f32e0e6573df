"""The thesis reproduction recomputes its figures from the shipped tables."""

from __future__ import annotations

import csv
import io
from importlib import resources

import pytest

from negobs.lab.geometry import reproduce
from negobs.lab.geometry.reproduce import EDGE, OUTDOOR, reproduce_all


def _by_metric(figures, table_prefix: str) -> dict[str, str]:
    return {f.metric: f.ours for f in figures if f.table.startswith(table_prefix)}


def test_recomputed_figures_match_the_readme() -> None:
    figures = reproduce_all()
    out = _by_metric(figures, "Table 5.2")
    assert out["test cases"] == "52"
    assert out["angle accuracy, Eq. 5.9 as written"] == "108.22 %"
    assert out["angle accuracy, angle alone"] == "88.38 %"
    assert out["width accuracy, Eq. 5.10"] == "89.83 %"
    assert out["widths below the truth"] == "36/52"
    assert out["system YES/NO against its own rule"].startswith("disagrees in 7/52")
    assert "Jennison2" in out["system YES/NO against its own rule"]
    lab = _by_metric(figures, "Table 5.1")
    assert lab["mean angle error, angle alone"] == "0.1424 deg"
    assert lab["pre-inclination column equal to the real angle"] == "16/16"
    edge = _by_metric(figures, "Table 6.1")
    assert edge["1 m decision agrees with the tape"] == "60/60"
    assert edge["average accuracy, Eq. 6.4"] == "0.99904"
    assert edge["average error distance, Eq. 6.5"] == "0.0083 m"
    assert edge["distances off by > 1 cm"] == "6/34"
    assert edge["largest distance error"].startswith("0.1746 m (PEARS3")
    # the thesis's claims are printed beside
    claims = {f.metric: f.thesis for f in figures if f.table.startswith("Table 5.2")}
    assert claims["angle accuracy, Eq. 5.9 as written"] == "97.7142 %"


def _patched_reader(monkeypatch, name: str, edit) -> None:
    text = resources.files("negobs.reference").joinpath(name).read_text(encoding="utf-8")
    rows = list(csv.DictReader(io.StringIO(text)))
    edit(rows)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    original = reproduce.read_reference

    def fake(n: str):
        return list(csv.DictReader(io.StringIO(buf.getvalue()))) if n == name else original(n)

    monkeypatch.setattr(reproduce, "read_reference", fake)


def test_figures_are_recomputed_not_hard_coded(monkeypatch) -> None:
    def fix_jennison2(rows):
        for r in rows:
            if r["name"] == "Jennison2":
                r["traversable_system"] = "NO"  # width 0.869 < 1: the rule says NO
    _patched_reader(monkeypatch, OUTDOOR, fix_jennison2)
    out = _by_metric(reproduce_all(), "Table 5.2")
    assert out["system YES/NO against its own rule"].startswith("disagrees in 6/52")

    def fix_pears3(rows):
        for r in rows:
            if r["case"] == "PEARS3":
                r["distance"] = "1.13"
    _patched_reader(monkeypatch, EDGE, fix_pears3)
    edge = _by_metric(reproduce_all(), "Table 6.1")
    assert edge["distances off by > 1 cm"] == "5/34"
    assert not edge["largest distance error"].startswith("0.1746")


def test_bad_reference_cell_is_named(monkeypatch) -> None:
    from negobs.core.errors import InputError

    def corrupt(rows):
        rows[3]["width"] = "wide"
    _patched_reader(monkeypatch, OUTDOOR, corrupt)
    with pytest.raises(InputError, match="width"):
        reproduce_all()
