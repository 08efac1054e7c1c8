"""Draw what the detector found on a frame: junctions, border line, values, state."""

from __future__ import annotations

from typing import Optional

import cv2
import numpy as np

from vdock.features import Features
from vdock.vision.detector import Detection

_COL = {"L": (60, 200, 60), "B": (255, 255, 255), "R": (0, 220, 255)}


def annotate(img: np.ndarray, det: Optional[Detection], feats: Optional[Features] = None,
             lines: tuple[str, ...] = ()) -> np.ndarray:
    """A copy of ``img`` with the detection drawn and text ``lines`` in the top-left corner."""
    out = img.copy()
    if det is not None and det.features.B_f:
        for name, f in det.raw.items():
            p = (int(round(f.u * 16)), int(round(f.v * 16)))
            cv2.circle(out, p, 6 * 16, (0, 0, 0), 3, cv2.LINE_AA, shift=4)
            cv2.circle(out, p, 6 * 16, _COL[name], 1, cv2.LINE_AA, shift=4)
            cv2.putText(out, name, (int(f.u) + 7, int(f.v) - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _COL[name], 1,
                        cv2.LINE_AA)
        b = det.raw["B"]
        cv2.line(out, (int(round(b.u * 16)), int(round(b.v * 16))), (int(round(b.u_bottom * 16)),
                 int(round(b.v_bottom * 16))), (255, 0, 255), 1, cv2.LINE_AA, shift=4)
    if det is not None and det.window is not None:
        x0, y0, x1, y1 = det.window
        cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (128, 128, 128), 1)
    f = feats if feats is not None else (det.features if det is not None else None)
    text = list(lines)
    if f is not None:
        fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
        text.insert(0, f"B_f={int(f.B_f)} uL={fmt(f.u_L)} uB={fmt(f.u_B)} uR={fmt(f.u_R)} dl={fmt(f.dl)}")
    for i, t in enumerate(text):
        y = 18 + 18 * i
        cv2.rectangle(out, (2, y - 13), (10 + 8 * len(t), y + 4), (0, 0, 0), -1)
        cv2.putText(out, t, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return out
