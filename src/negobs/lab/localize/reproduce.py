"""Reproduce the thesis's pothole-localisation evaluation (Table 4.3, Eq. 4.9-4.10).

Everything is recomputed from the shipped table (``negobs/reference/``); the thesis's own
statements are printed beside the recomputed values, with the formula used.
"""

from __future__ import annotations

import csv
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import InputError
from negobs.lab.localize.evaluate import THESIS_COLUMNS, decision_case

TABLE = "table_4_3_pothole_localisation.csv"

#: What the thesis states (ch. 4), printed beside the recomputed values.
THESIS = {
    "cases": 105,
    "average_confidence_pct": 89.67542,
    "average_error_distance_m": 0.008758667,
    "cases_off_by_more_than_0_4_m": 2,
    "error_rate": 2 / 105,
}


def read_table(path: str | Path | None = None) -> list[dict[str, float]]:
    """Rows of Table 4.3 (the shipped copy unless ``path`` is given), as floats."""
    if path is None:
        text = resources.files("negobs").joinpath("reference", TABLE).read_text("utf-8")
        source = f"negobs/reference/{TABLE}"
    else:
        source = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot read: {exc.strerror}", path=path) from None
    rows = []
    reader = csv.DictReader(text.splitlines())
    for i, row in enumerate(reader, start=2):
        try:
            rows.append({k: float(v) for k, v in row.items()})
        except (TypeError, ValueError):
            raise InputError("non-numeric value", path=source, line=i) from None
    if not rows:
        raise InputError("empty table", path=source)
    return rows


def reproduce(
    rows: list[dict[str, float]] | None = None, warn_distance_m: float = 1.0
) -> dict[str, Any]:
    """Recompute the thesis's localisation figures from Table 4.3."""
    rows = read_table() if rows is None else rows
    cam = {p: np.array([r[f"{k}_cam"] for r in rows]) for k, p in THESIS_COLUMNS.items()}
    real = {p: np.array([r[f"{k}_real"] for r in rows]) for k, p in THESIS_COLUMNS.items()}
    names = sorted(cam)
    err = np.stack([cam[p] - real[p] for p in names], axis=1)  # [cases, 5]
    zero = np.stack([cam[p] == 0 for p in names], axis=1)
    per_point = {
        p: {"mean_signed_m": round(float(err[:, i].mean()), 6),
            "mean_abs_m": round(float(np.abs(err[:, i]).mean()), 6),
            "mean_abs_without_zero_depth_m": round(float(np.abs(err[~zero[:, i], i]).mean()), 6),
            "zero_depth_readings": int(zero[:, i].sum())}
        for i, p in enumerate(names)
    }
    off = np.abs(err) > 0.4
    off_cases = [int(rows[i]["pothole"]) for i in np.nonzero(off.any(axis=1))[0]]
    # the 1 m decision on B, C, D against the tape measure
    bcd = ["B", "C", "D"]
    real_near = np.min([real[p] for p in bcd], axis=0)
    cam_bcd = np.stack([cam[p] for p in bcd], axis=1)
    # as the thesis's system behaved: a 0 (no depth) reading was not a near obstacle
    cam_near_thesis = np.where(cam_bcd > 0, cam_bcd, np.inf).min(axis=1)
    cases_thesis = [decision_case(rn <= warn_distance_m, cn <= warn_distance_m)
                    for rn, cn in zip(real_near, cam_near_thesis, strict=True)]
    # negobs's rule: a 0 reading is unknown depth, the detection is invalid and warns
    missing_any = (cam_bcd <= 0).any(axis=1)
    cases_negobs = [decision_case(rn <= warn_distance_m, bool(m or cn <= warn_distance_m))
                    for rn, cn, m in zip(real_near, cam_near_thesis, missing_any, strict=True)]

    def table(cases: list[str]) -> dict[str, Any]:
        out: dict[str, Any] = {k: cases.count(k) for k in ("timely", "clear", "early", "late")}
        out["agree"] = out["timely"] + out["clear"]
        for k in ("early", "late"):
            out[f"{k}_potholes"] = [int(rows[i]["pothole"]) for i, c in enumerate(cases)
                                    if c == k]
        return out

    zero_list = [{"pothole": int(rows[i]["pothole"]), "case": int(i + 1),
                  "point": names[j], "real_m": float(real[names[j]][i])}
                 for i, j in zip(*np.nonzero(zero), strict=True)]
    return {
        "cases": len(rows),
        "readings": int(err.size),
        "average_confidence_pct": round(float(np.mean([r["confidence"] for r in rows])), 5),
        "mean_signed_error_m": round(float(err.mean()), 9),
        "mean_abs_error_m": round(float(np.abs(err).mean()), 6),
        "mean_abs_error_without_zero_depth_m": round(float(np.abs(err[~zero]).mean()), 6),
        "per_point": per_point,
        "cases_off_by_more_than_0_4_m": len(off_cases),
        "off_by_more_than_0_4_m_potholes": off_cases,
        "error_rate": round(len(off_cases) / len(rows), 6),
        "decision_thesis_rule": table(cases_thesis),
        "decision_negobs_rule": table(cases_negobs),
        "zero_depth_readings": zero_list,
        "warn_distance_m": warn_distance_m,
        "thesis": dict(THESIS),
        "errors_for_plot": {p: [float(e) for e, z in zip(err[:, i], zero[:, i], strict=True)
                                if not z] for i, p in enumerate(names)},
    }


def report_text(r: dict[str, Any]) -> str:
    """The side-by-side table: the thesis's statement, the recomputed value, the formula."""
    t = r["thesis"]
    lines = [
        f"Thesis Table 4.3: {r['cases']} cases, {r['readings']} readings (A-E per case)",
        "",
        f"{'quantity':<44}{'thesis':>14}{'recomputed':>14}  formula",
        f"{'average confidence (%)':<44}{t['average_confidence_pct']:>14.5f}"
        f"{r['average_confidence_pct']:>14.5f}  mean(confidence)",
        f"{'average error distance (m) (Eq. 4.9)':<44}{t['average_error_distance_m']:>14.9f}"
        f"{r['mean_signed_error_m']:>14.9f}  mean(cam - real): a signed bias",
        f"{'mean absolute error (m)':<44}{'-':>14}{r['mean_abs_error_m']:>14.6f}"
        "  mean(|cam - real|), 0 readings as values",
        f"{'mean absolute error, no zero readings (m)':<44}{'-':>14}"
        f"{r['mean_abs_error_without_zero_depth_m']:>14.6f}  mean(|cam - real|), cam > 0",
        f"{'cases off by more than 0.4 m':<44}{t['cases_off_by_more_than_0_4_m']:>14d}"
        f"{r['cases_off_by_more_than_0_4_m']:>14d}  any |cam - real| > 0.4 "
        f"(potholes {', '.join(map(str, r['off_by_more_than_0_4_m_potholes']))})",
        f"{'error rate (Eq. 4.10)':<44}{t['error_rate']:>14.6f}{r['error_rate']:>14.6f}"
        "  cases off / cases",
        "",
        "Per point (cam - real, m):  point  mean signed  mean abs  mean abs (no 0)  zero readings",
    ]
    for p, s in r["per_point"].items():
        lines.append(f"{'':<28}{p:>5}  {s['mean_signed_m']:>11.5f}  {s['mean_abs_m']:>8.5f}"
                     f"  {s['mean_abs_without_zero_depth_m']:>15.5f}"
                     f"  {s['zero_depth_readings']:>13d}")
    w = r["warn_distance_m"]
    for key, title in (("decision_thesis_rule", "as the thesis's system (0 readings ignored)"),
                       ("decision_negobs_rule", "negobs rule (0 = unknown depth -> warn)")):
        d = r[key]
        lines += [
            "",
            f"The {w:g} m decision on B, C, D vs the tape measure, {title}:",
            f"  agree {d['agree']}/{r['cases']}; timely {d['timely']}, clear {d['clear']}, "
            f"early {d['early']} (potholes {d['early_potholes']}), "
            f"LATE {d['late']} (potholes {d['late_potholes']})",
        ]
    zeros = r["zero_depth_readings"]
    lines += ["", f"Zero-depth readings (the camera gave 0, no depth): {len(zeros)}"]
    for z in r["zero_depth_readings"]:
        lines.append(f"  pothole {z['pothole']} (case {z['case']}) point {z['point']}: "
                     f"tape {z['real_m']} m, system 0")
    return "\n".join(lines)
