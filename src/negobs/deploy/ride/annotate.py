"""The ride video's frames: detector boxes, the geometry overlays, distances, the chair's
corridor on the ground, a legend, and the banner: the shown decision and what limits it.

The corridor is the hazard map's (``hazards.chair_width_m / 2 + corridor_margin_m`` each
side of the chair's centreline, ``mount.lateral_offset_m`` from the camera: the parameters
the frame's map ran with), drawn on the level ground ``mount.camera_height_m`` below the
camera with the frame's IMU and colour intrinsics; a frame without a hazard map or an IMU
shows none. Banner and legend text are ASCII (OpenCV's Hershey fonts have no other).
"""

from __future__ import annotations

import re
from typing import Any

import cv2
import numpy as np

from negobs.deploy.camera.intrinsics import deproject_pixels, project_points
from negobs.deploy.geometry.imu import camera_to_level
from negobs.deploy.ride.hazards import hazard_pixels
from negobs.deploy.ride.sources import Frame

BANNER = {"GO": (40, 160, 60), "WARN": (0, 150, 255), "STOP": (30, 30, 220),
          "cannot_assess": (120, 120, 120)}  # BGR
OVERLAY = {"ground": (60, 200, 60), "ramp": (0, 200, 255), "hazard": (40, 40, 255)}  # BGR
DETECTOR_BOX = (0, 0, 255)  # BGR
CORRIDOR = (255, 200, 0)  # BGR
LEGEND = (("ground", OVERLAY["ground"]), ("ramp", OVERLAY["ramp"]),
          ("hazard", OVERLAY["hazard"]), ("detector box", DETECTOR_BOX),
          ("corridor", CORRIDOR))
#: channel name -> how the banner names it (the detector's distance is read in the depth)
CHANNEL_LABEL = {"detector": "detector+depth", "hazards": "hazard map", "edge": "edge",
                 "incline": "incline"}
_GO_SEEN = re.compile(r"^GO [\d.]+ m \(as seen (\d+ frames? ago): (.*?); this frame: ")
_GO_UNCONFIRMED = re.compile(r"^GO [\d.]+ m: WARN not confirmed \(.*?needed; (.*)\)$")
_GO_OWN = re.compile(r"^GO [\d.]+ m \((.*)\)$")


def _to_color_pixels(frame: Frame, uv: np.ndarray) -> np.ndarray:
    """Depth-frame pixels (u, v) -> colour-frame pixels (same optical centre)."""
    if frame.depth_intr == frame.color_intr or len(uv) == 0:
        return uv.astype(np.intp)
    rays = deproject_pixels(frame.depth_intr, uv[:, 0].astype(np.float64),
                            uv[:, 1].astype(np.float64), np.ones(len(uv)))
    return np.rint(project_points(frame.color_intr, rays)).astype(np.intp)


def _paint(img: np.ndarray, frame: Frame, uv: np.ndarray | None, colour: tuple, alpha: float
           ) -> None:
    if uv is None or len(uv) == 0:
        return
    px = _to_color_pixels(frame, np.asarray(uv).reshape(-1, 2))
    h, w = img.shape[:2]
    ok = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    px = px[ok]
    mask = np.zeros((h, w), np.uint8)
    mask[px[:, 1], px[:, 0]] = 1

    mask = cv2.dilate(mask, np.ones((3, 3), np.uint8)).astype(bool)
    img[mask] = (img[mask] * (1 - alpha) + np.array(colour) * alpha).astype(np.uint8)


def _label(why: str) -> str:
    """``channel: what`` with the channel named as :data:`CHANNEL_LABEL` names it."""
    name, sep, rest = why.partition(": ")
    return f"{CHANNEL_LABEL[name]}: {rest}" if sep and name in CHANNEL_LABEL else why


def go_limit(row: dict[str, Any]) -> str | None:
    """What bounds a shown GO's distance: the row's ``limited_by`` when the loop writes it,
    else the bound the decision's ``reason`` names (negobs.deploy.ride.decide words it so)."""
    if row.get("limited_by"):
        return _label(str(row["limited_by"]))
    reason = str(row.get("reason") or "")
    unconfirmed = _GO_UNCONFIRMED.match(reason)
    if unconfirmed:  # a WARN not confirmed yet: GO, no farther than its own bound
        inner = unconfirmed.group(1)
        limit = go_limit({"reason": inner}) if inner.startswith("GO ") else _label(inner)
        return f"{limit} (WARN not confirmed)"
    seen = _GO_SEEN.match(reason)
    if seen:
        return f"{_label(seen.group(2))} ({seen.group(1)})"
    own = _GO_OWN.match(reason)
    return _label(own.group(1)) if own else None


def banner_lines(row: dict[str, Any]) -> list[str]:
    """The banner's two lines: the shown decision with its distance or obstacle, then what
    limits it (a GO: its bound; an alarm: why it is held, what else is unknown; cannot
    assess: why)."""
    d, ob = row["decision"], row.get("obstacle")
    if d == "GO":
        dist = f" {row['allowed_m']:.2f} m" if row.get("allowed_m") is not None else ""
        limit = go_limit(row)
        return [f"GO{dist}", f"limited by: {limit}" if limit else str(row.get("reason", ""))]
    if d in ("WARN", "STOP"):
        title = d
        if ob:
            channel = CHANNEL_LABEL.get(ob.get("channel", ""), ob.get("channel", "?"))
            title += f" - {ob['kind']} {ob['distance_m']:.2f} m ({channel})"
        reason = str(row.get("reason", ""))  # held, or more unknown: the title is not all
        return [title, reason if row.get("held") or "; also " in reason else ""]
    return ["CANNOT ASSESS", str(row.get("reason", ""))]


def _ground_line(frame: Frame, h: float, a: tuple[float, float], b: tuple[float, float],
                 n: int = 24) -> np.ndarray | None:
    """Pixels of the level-ground segment ``a`` -> ``b`` ((X, Y) metres, ``h`` below the
    camera) in the colour image: sampled, the samples in front of the camera and near the
    image kept (``None``: fewer than two)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    level = np.column_stack([(1 - t) * np.array(a) + t * np.array(b), np.full((n, 1), -h)])
    cam = level @ camera_to_level(frame.imu)  # level -> camera: the rotation's transpose
    cam = cam[cam[:, 2] > 0.05]
    if len(cam) < 2:
        return None
    px = project_points(frame.color_intr, cam)
    w, hh = frame.color_intr.width, frame.color_intr.height
    ok = (np.abs(px[:, 0] - w / 2) < 1.5 * w) & (np.abs(px[:, 1] - hh / 2) < 1.5 * hh)
    return np.rint(px[ok]).astype(np.int32) if ok.sum() >= 2 else None


def draw_corridor(img: np.ndarray, frame: Frame, params: Any, row: dict[str, Any]) -> bool:
    """The corridor's two edges on the ground up to the map's range (``params``: the frame's
    HazardParams), and a bar across it where a GO ends or the shown obstacle lies."""
    if frame.imu is None or frame.color_intr is None:
        return False
    c, half, h = -params.lateral_offset_m, params.corridor_half_width_m, params.camera_height_m
    near, far = 0.0, params.range_m
    lines = [_ground_line(frame, h, (x, near), (x, far)) for x in (c - half, c + half)]
    bar = row.get("allowed_m") if row["decision"] == "GO" else (row.get("obstacle") or {}).get(
        "distance_m")
    for line in lines:
        if line is not None:
            cv2.polylines(img, [line], False, CORRIDOR, 2, cv2.LINE_AA)
    if bar is not None and 0 < bar <= far:
        across = _ground_line(frame, h, (c - half, bar), (c + half, bar), 8)
        if across is not None:
            cv2.polylines(img, [across], False, BANNER[row["decision"]], 3, cv2.LINE_AA)
    return any(line is not None for line in lines)


def _text_fit(img: np.ndarray, text: str, org: tuple[int, int], scale: float, thick: int,
              colour: tuple = (255, 255, 255)) -> None:
    """``text`` at ``org``, cut with ``...`` to fit the image's width."""
    font, room = cv2.FONT_HERSHEY_SIMPLEX, img.shape[1] - org[0] - 4
    text = text.encode("ascii", "replace").decode()
    while len(text) > 4 and cv2.getTextSize(text, font, scale, thick)[0][0] > room:
        text = text[: max(4, int(len(text) * 0.9)) - 3] + "..."
    cv2.putText(img, text, org, font, scale, colour, thick, cv2.LINE_AA)


def draw_legend(img: np.ndarray, top: int) -> None:
    """The overlay colours, top right below the banner."""
    w = img.shape[1]
    x0, row_h = w - 112, 15
    y1 = top + 6 + row_h * len(LEGEND)
    patch = img[top:y1, x0:w]
    patch[:] = (patch * 0.4).astype(np.uint8)
    for i, (name, colour) in enumerate(LEGEND):
        y = top + 4 + i * row_h
        cv2.rectangle(img, (x0 + 5, y + 2), (x0 + 15, y + 11), colour, -1)
        cv2.putText(img, name, (x0 + 20, y + 11), cv2.FONT_HERSHEY_SIMPLEX, 0.38,
                    (255, 255, 255), 1, cv2.LINE_AA)


def _draw_overlays(img: np.ndarray, frame: Frame, heavy: dict[str, Any]) -> None:
    """Ground, ramp and hazard pixels of the frame's heavy results."""
    edge, inc = heavy.get("edge"), heavy.get("incline")
    if edge is not None:
        _paint(img, frame, edge.ground_pixels, OVERLAY["ground"], 0.25)
    if inc is not None and inc.ramp_pixels is not None:
        _paint(img, frame, inc.ramp_pixels, OVERLAY["ramp"], 0.4)
    hz = hazard_pixels(heavy["hazards"]) if "hazards" in heavy else None
    if hz is not None:
        _paint(img, frame, hz, OVERLAY["hazard"], 0.5)


def _draw_boxes(img: np.ndarray, row: dict[str, Any]) -> None:
    """The detector's boxes (distance, confidence) and the depth channels' boxes."""
    for ob in row["channels"].get("detector", {}).get("obstacles", []):
        x0, y0, x1, y1 = (int(round(c)) for c in ob["box"])
        cv2.rectangle(img, (x0, y0), (x1, y1), DETECTOR_BOX, 2)
        cv2.putText(img, f"{ob['distance_m']:.2f} m {ob['confidence']:.2f}",
                    (x0, max(56, y0 - 6)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, DETECTOR_BOX, 1,
                    cv2.LINE_AA)
    for name in ("edge", "incline", "hazards"):
        for ob in row["channels"].get(name, {}).get("obstacles", []):
            if "box" in ob:
                x0, y0, x1, y1 = (int(round(c)) for c in ob["box"])
                cv2.rectangle(img, (x0, y0), (x1, y1), OVERLAY["hazard"], 1)


def annotate_frame(frame: Frame, row: dict[str, Any], heavy: dict[str, Any],
                   size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """A BGR image of the frame with the ride's findings, the corridor, a legend and the
    banner (:func:`banner_lines`) drawn."""
    if frame.color is None:
        img = np.full((size[1], size[0], 3), 40, np.uint8)
    else:
        img = np.ascontiguousarray(frame.color[..., ::-1])
    _draw_overlays(img, frame, heavy)
    hmap = heavy.get("hazards", {}).get("map")
    if hmap is not None:
        draw_corridor(img, frame, hmap.params, row)
    _draw_boxes(img, row)
    h, w = img.shape[:2]
    d = row["decision"]
    title, detail = banner_lines(row)
    cv2.rectangle(img, (0, 0), (w, 44), BANNER[d], -1)
    _text_fit(img, title, (8, 20), 0.6, 2)
    _text_fit(img, detail, (8, 38), 0.42, 1)
    draw_legend(img, 46)
    foot = f"frame {row['frame']}  t {row['t']:.2f} s  {row['latency_ms']['total']:.0f} ms"
    if row["problems"]:
        foot += "  " + row["reason"]
    cv2.rectangle(img, (0, h - 20), (w, h), (0, 0, 0), -1)
    _text_fit(img, foot, (6, h - 6), 0.42, 1)
    return img
