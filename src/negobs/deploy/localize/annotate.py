"""Draw a localisation result on the colour image: box, A-E, distances, the warning in red."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

GREEN = (40, 200, 60)
RED = (230, 30, 30)
GREY = (160, 160, 160)


def annotate(image_rgb: np.ndarray, result: dict[str, Any]) -> np.ndarray:
    """A copy of ``image_rgb`` with every detection of ``result`` (one frame) drawn."""
    img = np.ascontiguousarray(image_rgb.copy())
    font = cv2.FONT_HERSHEY_SIMPLEX
    for det in result.get("detections", []):
        colour = RED if det["warning"] else GREEN
        x0, y0, x1, y1 = (int(round(c)) for c in det["box"])
        cv2.rectangle(img, (x0, y0), (x1, y1), colour, 2)
        for name, p in det["points"].items():
            if p["pixel"] is None:
                continue
            u, v = p["pixel"]
            cv2.circle(img, (u, v), 4, colour if p["valid"] else GREY, -1)
            text = f"{name} {p['distance']:.2f}m" if p["valid"] else f"{name} no depth"
            cv2.putText(img, text, (u + 5, v - 5), font, 0.4, (255, 255, 255), 2, cv2.LINE_AA)
            cv2.putText(img, text, (u + 5, v - 5), font, 0.4, colour, 1, cv2.LINE_AA)
        label = f"{det['confidence']:.2f}"
        if not det.get("valid", True):
            label += " INVALID"
        cv2.putText(img, label, (x0, max(12, y0 - 8)), font, 0.45, colour, 1, cv2.LINE_AA)
    if result.get("warning"):
        cv2.rectangle(img, (0, 0), (img.shape[1] - 1, 26), RED, -1)
        cv2.putText(img, "WARNING: negative obstacle within safety distance", (6, 18), font,
                    0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img
