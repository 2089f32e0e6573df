"""The ride video's frames: detector boxes, the geometry overlays, distances, the banner."""

from __future__ import annotations

from typing import Any

import numpy as np

from negobs.camera.intrinsics import deproject_pixels, project_points
from negobs.ride.hazards import hazard_pixels
from negobs.ride.sources import Frame

BANNER = {"GO": (40, 160, 60), "WARN": (0, 150, 255), "STOP": (30, 30, 220),
          "cannot_assess": (120, 120, 120)}  # BGR
OVERLAY = {"ground": (60, 200, 60), "ramp": (0, 200, 255), "hazard": (40, 40, 255)}  # BGR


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
    import cv2

    mask = cv2.dilate(mask, np.ones((3, 3), np.uint8)).astype(bool)
    img[mask] = (img[mask] * (1 - alpha) + np.array(colour) * alpha).astype(np.uint8)


def annotate_frame(frame: Frame, row: dict[str, Any], heavy: dict[str, Any],
                   size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """A BGR image of the frame with the ride's findings and decision drawn."""
    import cv2

    if frame.color is None:
        img = np.full((size[1], size[0], 3), 40, np.uint8)
    else:
        img = np.ascontiguousarray(frame.color[..., ::-1])
    edge, inc = heavy.get("edge"), heavy.get("incline")
    if edge is not None:
        _paint(img, frame, edge.ground_pixels, OVERLAY["ground"], 0.25)
    if inc is not None and inc.ramp_pixels is not None:
        _paint(img, frame, inc.ramp_pixels, OVERLAY["ramp"], 0.4)
    hz = hazard_pixels(heavy["hazards"]) if "hazards" in heavy else None
    if hz is not None:
        _paint(img, frame, hz, OVERLAY["hazard"], 0.5)
    font = cv2.FONT_HERSHEY_SIMPLEX
    det = row["channels"].get("detector", {})
    for ob in det.get("obstacles", []):
        x0, y0, x1, y1 = (int(round(c)) for c in ob["box"])
        cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 255), 2)
        cv2.putText(img, f"{ob['distance_m']:.2f} m {ob['confidence']:.2f}", (x0, max(40, y0 - 6)),
                    font, 0.5, (0, 0, 255), 1, cv2.LINE_AA)
    for name in ("edge", "incline", "hazards"):
        for ob in row["channels"].get(name, {}).get("obstacles", []):
            if "box" in ob:
                x0, y0, x1, y1 = (int(round(c)) for c in ob["box"])
                cv2.rectangle(img, (x0, y0), (x1, y1), (40, 40, 255), 1)
    h, w = img.shape[:2]
    d = row["decision"]
    text = {"GO": f"GO {row['allowed_m']:.2f} m" if row["allowed_m"] is not None else "GO",
            "cannot_assess": "CANNOT ASSESS"}.get(d, d)
    ob = row.get("obstacle")
    if d in ("WARN", "STOP") and ob:
        text += f": {ob['kind']} {ob['distance_m']:.2f} m"
    cv2.rectangle(img, (0, 0), (w, 30), BANNER[d], -1)
    cv2.putText(img, text, (8, 22), font, 0.65, (255, 255, 255), 2, cv2.LINE_AA)
    foot = f"frame {row['frame']}  t {row['t']:.2f} s  {row['latency_ms']['total']:.0f} ms"
    if d == "cannot_assess" or row["problems"]:
        foot += "  " + row["reason"][:70]
    cv2.rectangle(img, (0, h - 20), (w, h), (0, 0, 0), -1)
    cv2.putText(img, foot, (6, h - 6), font, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return img
