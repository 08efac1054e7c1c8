"""Kalman tracking of the marker features (filterpy).

One constant-velocity filter per vertex over its image column u; B's filter
also carries dl.  Each cycle:

- predict, with the camera's commanded turn rate as a control input: turning
  the camera left by d(theta) moves a point at column u right by
  kx (1 + ((u - u0)/kx)^2) d(theta);
- gate the measurement by its Mahalanobis distance; a rejected measurement is
  treated as a miss, unless the next one agrees with it (a real jump such as
  a kick, not an outlier), which re-initialises the filter;
- through a miss, report the prediction, for at most ``max_missed`` frames;
  after that the vertex is lost (for B: ``B_f`` false).
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from filterpy.kalman import KalmanFilter

from vdock.config import Config
from vdock.features import Features, Vertex


class VertexTrack:
    """Kalman filter over [u, du/dt] (and [dl, d(dl)/dt] when ``with_dl``)."""

    def __init__(self, cfg: Config, with_dl: bool):
        self.t = cfg.tracker
        self.kx, self.u0 = cfg.camera.kx_px, cfg.camera.u0_px
        self.with_dl = with_dl
        self.kf: Optional[KalmanFilter] = None
        self.missed = 0
        self.v = 0.0  # last measured image row of the junction (display only)
        self._pending: Optional[np.ndarray] = None  # a rejected measurement, awaiting confirmation

    @property
    def alive(self) -> bool:
        return self.kf is not None

    def _new(self, z: np.ndarray) -> None:
        n = 4 if self.with_dl else 2
        kf = KalmanFilter(dim_x=n, dim_z=n // 2)
        kf.x = np.zeros((n, 1))
        kf.x[0, 0] = z[0]
        if self.with_dl:
            kf.x[2, 0] = z[1]
        kf.H = np.zeros((n // 2, n))
        kf.H[0, 0] = 1.0
        if self.with_dl:
            kf.H[1, 2] = 1.0
        r = self.t.meas_sigma_px ** 2
        kf.R = np.eye(n // 2) * r
        kf.P = np.eye(n) * r
        for i in range(1, n, 2):
            kf.P[i, i] = 200.0 ** 2  # unknown rate
        self.kf = kf
        self.missed = 0
        self._pending = None

    def _predict(self, dt: float, cam_rate_rad_s: float) -> None:
        kf = self.kf
        n = kf.dim_x
        F = np.eye(n)
        Q = np.zeros((n, n))
        q = self.t.accel_sigma_px_s2 ** 2
        blk = np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]]) * q
        for i in range(0, n, 2):
            F[i, i + 1] = dt
            Q[i:i + 2, i:i + 2] = blk
        kf.F, kf.Q = F, Q
        u = None
        if self.t.use_commanded_rate and cam_rate_rad_s:
            x = (kf.x[0, 0] - self.u0) / self.kx
            B = np.zeros((n, 1))
            B[0, 0] = self.kx * (1.0 + x * x) * dt
            kf.predict(u=np.array([[cam_rate_rad_s]]), B=B)
        else:
            kf.predict(u=u)

    def step(self, z: Optional[np.ndarray], dt: float, cam_rate_rad_s: float) -> bool:
        """Advance one frame with measurement ``z`` (or None); True while the track is alive."""
        if self.kf is None:
            if z is not None:
                self._new(z)
                return True
            return False
        self._predict(dt, cam_rate_rad_s)
        if z is not None:
            kf = self.kf
            y = z.reshape(-1, 1) - kf.H @ kf.x
            S = kf.H @ kf.P @ kf.H.T + kf.R
            d2 = float((y.T @ np.linalg.solve(S, y))[0, 0])
            if d2 <= self.t.gate_sigma ** 2:
                kf.update(z.reshape(-1, 1))
                self.missed = 0
                self._pending = None
                return True
            # outlier, or a real jump? a jump repeats in the next frame
            if self._pending is not None and abs(self._pending[0] - z[0]) < 4.0 * self.t.gate_sigma * max(
                    1.0, self.t.meas_sigma_px) + abs(cam_rate_rad_s) * self.kx * dt:
                self._new(z)
                return True
            self._pending = z.copy()
        else:
            self._pending = None
        self.missed += 1
        far = self.with_dl and float(self.kf.x[2, 0]) < self.t.far_dl_px
        if self.missed > (self.t.max_missed_far if far else self.t.max_missed):
            self.kf = None
            return False
        return True

    @property
    def u(self) -> float:
        return float(self.kf.x[0, 0])

    @property
    def dl(self) -> float:
        return float(self.kf.x[2, 0])


class FeatureTracker:
    """Smooths features over frames; predicts through up to ``max_missed`` misses."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.tracks = {"L": VertexTrack(cfg, False), "B": VertexTrack(cfg, True), "R": VertexTrack(cfg, False)}
        self.b_lost = True

    def reset(self) -> None:
        self.__init__(self.cfg)

    def update(self, meas: Features, dt: float, cam_rate_rad_s: float = 0.0) -> Features:
        """Fuse this frame's detection; returns the tracked features."""
        if not self.cfg.tracker.enabled:
            return meas
        out = Features.none()
        b = self.tracks["B"]
        zb = np.array([meas.u_B, meas.dl]) if meas.B_f and meas.u_B is not None and meas.dl is not None else None
        if self.b_lost and zb is not None:
            # reacquisition: start every track afresh
            for t in self.tracks.values():
                t.kf = None
        alive = b.step(zb, dt, cam_rate_rad_s)
        self.b_lost = not alive
        if not alive:
            for t in ("L", "R"):
                self.tracks[t].kf = None
            return out
        out.B_f = True
        out.u_B, out.dl = b.u, max(1e-6, b.dl)
        vb = meas.vertices.get("B") if zb is not None else None
        if vb is not None:
            b.v = vb.v
        out.vertices["B"] = Vertex(out.u_B, b.v)
        for name in ("L", "R"):
            tr = self.tracks[name]
            u = getattr(meas, f"u_{name}")
            z = np.array([u]) if u is not None else None
            if tr.step(z, dt, cam_rate_rad_s):
                vv = meas.vertices.get(name)
                if vv is not None:
                    tr.v = vv.v
                setattr(out, f"u_{name}", tr.u)
                out.vertices[name] = Vertex(tr.u, tr.v)
        return out


def camera_rate(w_body_rad_s: float, servo_now_deg: float, servo_prev_deg: float, dt: float) -> float:
    """The camera's turn rate: body rate plus the servo's (both counter-clockwise positive)."""
    if dt <= 0:
        return w_body_rad_s
    return w_body_rad_s + math.radians(servo_now_deg - servo_prev_deg) / dt
