"""YOLO loss: CIoU box loss + BCE objectness + BCE class, with an explicit assignment rule.

Assignment rule (YOLOv5's, which suits the ``2 sigmoid - 0.5`` decoding of the detector):

1. a ground-truth box is matched to an anchor of a head when neither side ratio
   (box / anchor, in width and in height, either way round) exceeds ``anchor_t`` (4.0); a box
   may match several anchors on both heads (every anchor within the ratio), which gives many
   positives per box and fast learning on small data;
2. for a matched anchor, the grid cell holding the box centre and the two neighbouring cells
   nearest the centre (left/right and up/down) are positives: the decoding reaches
   ``-0.5 .. 1.5`` cells, so they can predict the box.

Each positive gets ``1 - CIoU`` as its box loss (torchvision's ``complete_box_iou_loss``) and
a BCE class loss; the objectness target is the CIoU of its prediction (detached, clipped at
0) and every other cell's target is 0. Objectness loss is averaged per head and weighted by
``balance`` (stride 16 first). Targets are ``[M, 6]`` rows ``image_index, cls, x0, y0, x1, y1``
in network-input pixels; an image without boxes only contributes objectness (all zeros).

The box parameterisation is the model's own (``box_param``): ``("yolov5", ...)`` for
:class:`~negobs.pipeline.training.detector.Detector` (``2 sigmoid - 0.5``, ``(2 sigmoid)^2
anchor``),
``("darknet", scale_x_y per head)`` for a Darknet ``[yolo]`` network
(``sigmoid * s - (s - 1) / 2``, ``exp(tw) anchor``). Neighbouring cells are positives only as
far as the decoding reaches beyond its cell: ``(s - 1) / 2`` (0.5 for YOLOv5's s = 2, none for
Darknet's s = 1).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchvision.ops import complete_box_iou_loss

_OFFSETS = torch.tensor([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]], dtype=torch.float32)


class YoloLoss(nn.Module):
    """Loss of a :class:`~negobs.pipeline.training.detector.Detector`'s raw outputs."""

    def __init__(
        self,
        anchors: torch.Tensor,
        strides: Sequence[int],
        num_classes: int,
        *,
        box_gain: float = 0.05,
        obj_gain: float = 1.0,
        cls_gain: float = 0.5,
        anchor_t: float = 4.0,
        balance: Sequence[float] = (4.0, 1.0),
        box_param: tuple[str, Sequence[float]] | None = None,
    ) -> None:
        super().__init__()
        kind, scales = box_param or ("yolov5", (2.0,) * len(strides))
        if kind not in ("yolov5", "darknet"):
            raise ValueError(f"box_param must be yolov5 or darknet, got {kind!r}")
        self.box_kind, self.scales = kind, tuple(float(v) for v in scales)
        self.register_buffer("anchors", anchors.detach().clone().float())
        self.strides = tuple(int(s) for s in strides)
        self.num_classes = num_classes
        self.box_gain, self.obj_gain, self.cls_gain = box_gain, obj_gain, cls_gain
        self.anchor_t = anchor_t
        self.balance = tuple(balance)
        self.bce = nn.BCEWithLogitsLoss()

    def forward(
        self, outs: list[torch.Tensor], targets: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Total loss (scaled by batch size, as YOLOv5) and its parts for logging."""
        device = outs[0].device
        lbox = torch.zeros((), device=device)
        lobj = torch.zeros((), device=device)
        lcls = torch.zeros((), device=device)
        targets = targets.to(device)
        for i, p in enumerate(outs):
            tobj = torch.zeros(p.shape[:4], device=device, dtype=p.dtype)
            b, a, gj, gi, tbox, tcls = self._assign(i, p.shape, targets)
            if b.numel():
                ps = p[b, a, gj, gi]
                pxy, pwh = self._decode(i, ps, a)
                pbox = torch.cat([pxy - pwh / 2, pxy + pwh / 2], dim=1)
                closs = complete_box_iou_loss(pbox, tbox, reduction="none")
                lbox = lbox + closs.mean()
                tobj[b, a, gj, gi] = (1.0 - closs.detach()).clamp(0).to(tobj.dtype)
                if self.num_classes > 1:
                    t = torch.zeros_like(ps[:, 5:])
                    t[torch.arange(len(tcls), device=device), tcls] = 1.0
                    lcls = lcls + self.bce(ps[:, 5:], t)
                else:
                    lcls = lcls + self.bce(ps[:, 5:], torch.ones_like(ps[:, 5:]))
            lobj = lobj + self.bce(p[..., 4], tobj) * self.balance[i]
        bs = outs[0].shape[0]
        lbox, lobj, lcls = lbox * self.box_gain, lobj * self.obj_gain, lcls * self.cls_gain
        total = (lbox + lobj + lcls) * bs
        parts = {k: float(v.detach()) for k, v in (("box", lbox), ("obj", lobj), ("cls", lcls))}
        return total, parts

    def _decode(self, level: int, ps: torch.Tensor, a: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Centre (cell units, from the cell corner) and size (cells) of positives ``ps``."""
        anchor = self.anchors[level][a] / self.strides[level]
        if self.box_kind == "yolov5":
            return ps[:, :2].sigmoid() * 2 - 0.5, (ps[:, 2:4].sigmoid() * 2) ** 2 * anchor
        s = self.scales[level]
        # exp clamped (e^6 = 403 anchors) so an early wild prediction cannot overflow
        return ps[:, :2].sigmoid() * s - (s - 1) / 2, ps[:, 2:4].clamp(max=6.0).exp() * anchor

    def _assign(self, level: int, shape: torch.Size, targets: torch.Tensor):
        """Positives of one head: image, anchor, cell row/col, target box (cell units), class."""
        device = targets.device
        _, na, h, w, _ = shape
        stride = self.strides[level]
        empty = torch.zeros(0, dtype=torch.long, device=device)
        if targets.numel() == 0:
            return empty, empty, empty, empty, torch.zeros(0, 4, device=device), empty
        xyxy = targets[:, 2:6] / stride
        gxy = (xyxy[:, :2] + xyxy[:, 2:]) / 2
        gwh = (xyxy[:, 2:] - xyxy[:, :2]).clamp(min=1e-6)
        anc = self.anchors[level] / stride  # [A, 2]
        ratio = gwh[None] / anc[:, None]  # [A, M, 2]
        ok = torch.max(ratio, 1 / ratio).max(dim=2).values < self.anchor_t  # [A, M]
        a_idx, m_idx = ok.nonzero(as_tuple=True)
        if a_idx.numel() == 0:
            return empty, empty, empty, empty, torch.zeros(0, 4, device=device), empty
        gxy, gwh = gxy[m_idx], gwh[m_idx]
        size = torch.tensor([w, h], device=device, dtype=gxy.dtype)
        inv = size - gxy
        g = min(0.5, max(0.0, (self.scales[level] - 1) / 2))  # reach beyond the cell
        left, up = ((gxy % 1 < g) & (gxy > 1)).T
        right, down = ((inv % 1 < g) & (inv > 1)).T
        use = torch.stack([torch.ones_like(left), left, up, right, down])  # [5, P]
        offsets = (_OFFSETS.to(device)[:, None, :] * g).expand(5, len(gxy), 2)[use]
        rep = use.nonzero(as_tuple=True)[1]
        gxy_r, gwh_r = gxy[rep], gwh[rep]
        gij = (gxy_r - offsets).long()
        gi = gij[:, 0].clamp(0, w - 1)
        gj = gij[:, 1].clamp(0, h - 1)
        rel = gxy_r - torch.stack([gi, gj], dim=1).to(gxy_r.dtype)
        tbox = torch.cat([rel - gwh_r / 2, rel + gwh_r / 2], dim=1)
        b = targets[m_idx[rep], 0].long()
        cls = targets[m_idx[rep], 1].long()
        return b, a_idx[rep], gj, gi, tbox, cls
