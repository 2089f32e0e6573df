"""Recompute the thesis's incline (Tables 5.1, 5.2) and edge (Table 6.1) figures from its
own tables, shipped in ``negobs/reference/``; each figure is printed beside the thesis's.

Nothing here is hard-coded but the thesis's *claims* (``thesis`` column); every ``ours``
value is computed from the CSV rows with the formula named beside it.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, dataclass
from importlib import resources
from typing import Any

from negobs.core.errors import InputError
from negobs.deploy.geometry.config import InclineParams
from negobs.deploy.geometry.edge import min_safe_distance
from negobs.deploy.geometry.incline import TRAVERSABLE, decide_incline

LAB = "table_5_1_incline_lab.csv"
OUTDOOR = "table_5_2_incline_outdoor.csv"
EDGE = "table_6_1_curb_edge.csv"


@dataclass
class Figure:
    table: str
    metric: str
    thesis: str
    ours: str
    formula: str


def read_reference(name: str) -> list[dict[str, str]]:
    """Rows of a reference CSV shipped in ``negobs.reference``."""
    try:
        text = resources.files("negobs.reference").joinpath(name).read_text(encoding="utf-8")
    except (FileNotFoundError, OSError) as exc:
        raise InputError(f"reference table missing from the package: {exc}", path=name) from None
    return list(csv.DictReader(io.StringIO(text)))


def _num(row: dict[str, str], key: str, table: str, line: int) -> float:
    try:
        return float(row[key])
    except (KeyError, ValueError):
        raise InputError(f"not a number: {row.get(key)!r}", path=table, line=line,
                         field=key) from None


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else math.nan


def thesis_rule() -> InclineParams:
    """The thesis's traversable rule: angle <= 8 deg and width >= 1 m, no margins."""
    return InclineParams(max_angle_deg=8.0, angle_margin_deg=0.0, width_margin_m=0.0,
                         check_pre_inclination=False)


def incline_figures(name: str, table: str, claims: dict[str, str]) -> list[Figure]:
    rows = read_reference(name)
    n = len(rows)
    ang = [_num(r, "angle", name, i + 2) for i, r in enumerate(rows)]
    pre = [_num(r, "pre_inclination", name, i + 2) for i, r in enumerate(rows)]
    wid = [_num(r, "width", name, i + 2) for i, r in enumerate(rows)]
    real = [_num(r, "real_angle", name, i + 2) for i, r in enumerate(rows)]
    rwid = [_num(r, "real_width", name, i + 2) for i, r in enumerate(rows)]
    eq59 = _mean([(a + p) / t * 100 for a, p, t in zip(ang, pre, real, strict=False)])
    alone = _mean([a / t * 100 for a, t in zip(ang, real, strict=False)])
    width_acc = _mean([w / t * 100 for w, t in zip(wid, rwid, strict=False)])
    below = sum(w < t for w, t in zip(wid, rwid, strict=False))
    err_sum = [abs(t - (a + p)) for a, p, t in zip(ang, pre, real, strict=False)]
    err_alone = [abs(t - a) for a, t in zip(ang, real, strict=False)]
    rule = thesis_rule()
    std = InclineParams(angle_margin_deg=0.0, width_margin_m=0.0, check_pre_inclination=False)
    disagree = []
    for r, a, w in zip(rows, ang, wid, strict=False):
        ours = decide_incline(a, 0.0, w, True, rule)[0] == TRAVERSABLE
        if ours != (r["traversable_system"].strip().upper() == "YES"):
            disagree.append(r["name"])
    real_yes = sum(r["traversable_real"].strip().upper() == "YES" for r in rows)
    std_fail = sum(
        r["traversable_real"].strip().upper() == "YES"
        and decide_incline(t, 0.0, w, True, std)[0] != TRAVERSABLE
        for r, t, w in zip(rows, real, rwid, strict=False)
    )
    pre_eq_real = sum(abs(p - t) < 1e-9 for p, t in zip(pre, real, strict=False))
    f = [
        Figure(table, "test cases", claims.get("cases", "-"), str(n), "rows of the table"),
        Figure(table, "angle accuracy, Eq. 5.9 as written", claims["angle_acc"],
               f"{eq59:.2f} %", "mean((angle + pre) / real_angle) * 100"),
        Figure(table, "angle accuracy, angle alone", "-", f"{alone:.2f} %",
               "mean(angle / real_angle) * 100"),
        Figure(table, "width accuracy, Eq. 5.10", claims["width_acc"], f"{width_acc:.2f} %",
               "mean(width / real_width) * 100"),
        Figure(table, "widths below the truth", claims.get("below", "-"), f"{below}/{n}",
               "count(width < real_width)"),
        Figure(table, "mean angle error, Eq. 5.11", claims.get("mean_err", "-"),
               f"{_mean(err_sum):.4f} deg", "mean|real - (angle + pre)|"),
        Figure(table, "mean angle error, angle alone", "-", f"{_mean(err_alone):.4f} deg",
               "mean|real - angle|"),
        Figure(table, "cases off by > 0.5 deg (Eq. 5.12)", claims.get("err_rate", "-"),
               f"{sum(e > 0.5 for e in err_sum)}/{n}", "count(|real - (angle + pre)| > 0.5)"),
        Figure(table, "system YES/NO against its own rule", "agrees (implied)",
               f"disagrees in {len(disagree)}/{n}" + (f" ({', '.join(disagree)})"
                                                      if disagree else ""),
               "YES iff angle <= 8 and width >= 1 (negobs decide_incline, thesis preset)"),
        Figure(table, "'YES (real)' ramps the 1:12 standard rejects", "-",
               f"{std_fail}/{real_yes}",
               "real angle > atan(1/12) = 4.76 deg or real width < 1 m"),
    ]
    if name == LAB:
        f.append(Figure(table, "pre-inclination column equal to the real angle", "-",
                        f"{pre_eq_real}/{n}", "count(pre_inclination == real_angle)"))
    return f


def edge_figures() -> list[Figure]:
    rows = read_reference(EDGE)
    n = len(rows)
    table = "Table 6.1 (curb/edge)"
    agree, ratios, abs_err, dist_err, case_ratio = 0, [], [], [], []
    cases_off_4cm = 0
    largest = (0.0, "")
    msd_over_1 = 0
    for i, r in enumerate(rows):
        line = i + 2
        d_real = _num(r, "distance_real", EDGE, line)
        stop = r["distance"].strip().upper() == "STOP"
        agree += stop == (d_real < 1.0)
        off = False
        pairs = []
        if not stop:
            pairs.append(("d", _num(r, "distance", EDGE, line), d_real))
        if r["dc"].strip().upper() != "N/A":
            pairs.append(("c", _num(r, "dc", EDGE, line), _num(r, "dc_real", EDGE, line)))
        msd = _num(r, "min_safe_distance", EDGE, line)
        msd_over_1 += msd > 1
        pairs.append(("sd", msd, _num(r, "min_safe_distance_real", EDGE, line)))
        case_ratio.append(_mean([truth / system for _, system, truth in pairs]))
        for kind, system, truth in pairs:
            ratios.append(truth / system)
            abs_err.append(abs(truth - system))
            off |= abs(truth - system) > 0.04
            if kind == "d":
                dist_err.append(abs(truth - system))
                if abs(truth - system) > largest[0]:
                    largest = (abs(truth - system), f"{r['case']}: {system} vs {truth}")
        cases_off_4cm += off
    h = 0.5324
    examples = [("KENEDYST1", 31.0599, "0.78096"), ("PEARS2", 31.0599, "0.61602974"),
                ("GRIMOND2", 44.66, "0.544911")]
    f = [
        Figure(table, "test cases", "60", str(n), "rows of the table"),
        Figure(table, "1 m decision agrees with the tape", "-", f"{agree}/{n}",
               "STOP iff distance_real < 1 m"),
        Figure(table, "average accuracy, Eq. 6.4", "0.999701723", f"{_mean(case_ratio):.5f}",
               "mean over cases of the case's mean real/system ratio (D, DC, minSafeDistance)"),
        Figure(table, "average accuracy, per reading", "-", f"{_mean(ratios):.5f}",
               f"mean(real / system) over {len(ratios)} readings"),
        Figure(table, "average error distance, Eq. 6.5", "0.0034150 m",
               f"{_mean(abs_err):.4f} m", f"mean|real - system| over {len(abs_err)} readings"),
        Figure(table, "distances off by > 1 cm", "2", f"{sum(e > 0.01 for e in dist_err)}"
               f"/{len(dist_err)}", "count(|distance_real - distance| > 0.01)"),
        Figure(table, "largest distance error", "0.02769 m", f"{largest[0]:.4f} m "
               f"({largest[1]})", "max|distance_real - distance|"),
        Figure(table, "cases with a reading off by > 4 cm (Eq. 6.6)", "1/60",
               f"{cases_off_4cm}/{n}", "count(any |real - system| > 0.04)"),
        Figure(table, "rows meeting condition (ii) minSafeDistance > 1", "all traversable "
               "rows (as stated)", f"{msd_over_1}/{n}", "count(min_safe_distance > 1)"),
    ]
    for case, tilt, claim in examples:
        f.append(Figure(table, f"Eq. 6.3 for {case} (h {h} m, tilt {tilt} deg)", claim,
                        f"{min_safe_distance(h, tilt):.5f} m", "|h / sin(180 deg - tilt)|"))
    return f


def reproduce_all() -> list[Figure]:
    """Every figure of the three tables."""
    out = incline_figures(OUTDOOR, "Table 5.2 (outdoor ramps)", {
        "cases": "67", "angle_acc": "97.7142 %", "width_acc": "89.572 %",
        "below": "all", "mean_err": "0.23094803 deg", "err_rate": "1/67"})
    out += incline_figures(LAB, "Table 5.1 (lab ramp)", {
        "cases": "16", "angle_acc": "99.4785 %", "width_acc": "94.003 %"})
    out += edge_figures()
    return out


def figures_json(figures: list[Figure]) -> dict[str, Any]:
    return {"figures": [asdict(f) for f in figures]}
