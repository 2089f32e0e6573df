"""Run a torch detector over letterboxed samples: decode, select (score + NMS), map back.

Selection is :func:`negobs.deploy.runtime.postprocess.select_detections` and the mapping back is the
sample's :class:`~negobs.deploy.runtime.letterbox.Letterbox`, so these are the deployed runtime's
steps.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from negobs.deploy.runtime.postprocess import select_detections

#: Candidates kept per image before NMS (highest scores) and detections kept after it.
PRE_NMS_TOP_K = 1000
MAX_DETECTIONS = 300


def predict_samples(
    model: torch.nn.Module,
    samples: Sequence,
    *,
    conf_threshold: float = 0.001,
    nms_iou: float = 0.45,
    batch_size: int = 16,
    device: str | torch.device = "cpu",
) -> list[np.ndarray]:
    """``[K, 6]`` detections ``x0 y0 x1 y1 score cls`` in ORIGINAL pixels, one per sample."""
    was_training = model.training
    model.eval()
    out: list[np.ndarray] = []
    with torch.no_grad():
        for start in range(0, len(samples), batch_size):
            chunk = samples[start : start + batch_size]
            x = torch.from_numpy(np.stack([s.canvas for s in chunk]).transpose(0, 3, 1, 2).copy())
            x = x.to(device).float() / 255.0
            decoded = model(x, decode=True).float().cpu().numpy()
            for s, dec in zip(chunk, decoded, strict=True):
                score = dec[:, 4] * dec[:, 5:].max(axis=1)
                if len(score) > PRE_NMS_TOP_K:
                    dec = dec[np.argpartition(-score, PRE_NMS_TOP_K)[:PRE_NMS_TOP_K]]
                det = select_detections(dec, conf_threshold, nms_iou, MAX_DETECTIONS)
                if len(det):
                    det = det.astype(np.float64)
                    det[:, :4] = s.lb.to_original(det[:, :4])
                    det = det[(det[:, 2] > det[:, 0]) & (det[:, 3] > det[:, 1])]
                out.append(det)
    model.train(was_training)
    return out
