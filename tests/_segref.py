"""A plain NumPy/SciPy re-statement of one limb's per-frame segmentation step (DESIGN §4.3
steps 1–4, seed §3.2), written from the method, not from the kernel: the reference the numba
kernel :func:`streamer.segment.step.limb_step` is checked against (tests/test_segstep.py).

Independent pieces: the limb frame from the torso axes with ``np.cross``; the plane by a
two-pass covariance and ``np.linalg.eigh`` on the plane's own point list (the kernel keeps
running scatter sums and a Jacobi solver); the low-pass by ``scipy.signal.butter`` /
``lfilter`` with ``lfilter_zi`` (the kernel: its own biquad); RLS and its 1-D smoother in
matrix form; the speed by a Savitzky–Golay derivative with ``scipy.signal.savgol_coeffs``.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import butter, lfilter, lfilter_zi, savgol_coeffs

from streamer.segment.params import SegmentParams
from streamer.skeleton import JOINT_INDEX as J
from streamer.skeleton import Limb

EV_MISSING, EV_EXIT, EV_MERGE_DUE, EV_PEAK, EV_VEXT = 1, 2, 4, 8, 16


def limb_vectors(joints: np.ndarray, limb: Limb) -> np.ndarray | None:
    """(2, 3) upper- and lower-limb vectors in the limb frame, or None (DESIGN §4.3: x across the
    shoulders/hips r → l, z up the thoracic spine for arms, world up for legs, y = z × x)."""
    arm = limb.name.endswith("arm")
    a, b = (J["l_shoulder"], J["r_shoulder"]) if arm else (J["l_hip"], J["r_hip"])
    need = [a, b, *limb.joints] + ([J["neck"], J["chest"]] if arm else [])
    if not np.isfinite(joints[need]).all():
        return None
    z = joints[J["neck"]] - joints[J["chest"]] if arm else np.array([0.0, 0.0, 1.0])
    if np.linalg.norm(z) < 1e-9:
        return None
    z = z / np.linalg.norm(z)
    across = joints[a] - joints[b]
    x = across - (across @ z) * z
    if np.linalg.norm(x) < 1e-6 * max(np.linalg.norm(across), 1e-9):
        return None
    x = x / np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    r, h, e = limb.joints
    return np.stack([R @ (joints[h] - joints[r]), R @ (joints[e] - joints[h])])


def tls_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sign-normalised TLS plane (4,) and covariance eigenvalues (3,) descending."""
    mu = points.mean(axis=0)
    w, v = np.linalg.eigh((points - mu).T @ (points - mu) / len(points))
    n = v[:, 0]
    k = 0
    for i in (1, 2):
        if abs(n[i]) > abs(n[k]) + 1e-12:
            k = i
    n = -n if n[k] < 0 else n
    return np.append(n, -n @ mu), w[::-1]


def _unit(v: np.ndarray) -> np.ndarray:
    nv = np.linalg.norm(v)
    return v / nv if nv > 1e-9 else np.zeros(3)


class RefLimbStep:
    """``step(joints) -> event bits``; the quantities the kernel keeps are attributes."""

    def __init__(self, limb: Limb, fps: float, params: SegmentParams):
        self.limb, self.fps, self.p = limb, fps, params
        if 0 < params.cutoff_hz < fps / 2:
            self.b, self.a = butter(2, params.cutoff_hz, fs=fps)
        else:
            self.b, self.a = np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
        self.sg = savgol_coeffs(2 * params.speed_half_window + 1, 1, deriv=1, use="dot")
        self.a_mean = min(1.0, 1.0 / (params.demean_s * fps))
        self.a_smean = min(1.0, 1.0 / (params.smean_s * fps))
        self.n = 0
        self.own: list[np.ndarray] = []        # points of the open plane
        self.plane_start, self.merge_pending = 0, False
        self.exit_span = (0, 0)
        self.closed: np.ndarray | None = None  # points of the last closed plane (k last removed)
        self.u_prev = np.zeros(3)
        self.normal: np.ndarray | None = None
        self.cross_ema = np.zeros(3)
        self.theta_root = 0.0
        self.zi = [None, None]
        self.mean = np.zeros(2)
        self.ys: list[np.ndarray] = []           # de-meaned angles per frame count
        self.Theta, self.P = np.zeros((4, 2)), np.eye(4) / params.delta
        self.d = 0.0
        self.s_est, self.s_p, self.s_mean = 0.0, 1.0, 0.0
        self.s: list[float] = []
        self.units: list[np.ndarray] = []        # (6,) unit upper/lower vectors per frame count
        self.v: dict[int, float] = {}            # speed (rad/s) by frame count
        self.seek_max, self.vmin, self.vmax, self.tmin, self.tmax = False, np.inf, 0.0, 0, 0
        self.peak_t, self.extremum = -1, None

    # ---- 1. greedy plane segmentation ----
    def _planes(self, p: np.ndarray) -> tuple[int, bool, np.ndarray | None]:
        ev, determined, plane = 0, False, None
        if len(self.own) >= 3:
            plane, w = tls_plane(np.array(self.own))
            determined = np.sqrt(max(w[1], 0.0)) >= self.p.min_spread
        if len(self.own) >= self.p.m and determined and abs(plane[:3] @ p + plane[3]) > self.p.d_th:
            kk = min(self.p.k, len(self.own) - 1)   # the transition frames leave the closed plane
            self.closed = np.array(self.own[:len(self.own) - kk])
            self.exit_span = (self.plane_start, self.n - kk)
            ev |= EV_EXIT | (EV_MERGE_DUE if self.merge_pending else 0)
            self.own, self.plane_start, self.merge_pending, determined = [], self.n, True, False
        self.own.append(p)
        if self.merge_pending and len(self.own) == self.p.n_merge and not ev & EV_EXIT:
            ev |= EV_MERGE_DUE
            self.merge_pending = False
        return ev, determined, plane

    # ---- speed and its extrema (hysteresis) ----
    def _speed(self) -> int:
        h = self.p.speed_half_window
        if self.p.cues & 4 == 0 or self.n < 2 * h:
            return 0
        U = np.array(self.units[self.n - 2 * h:self.n + 1])            # (2h + 1, 6)
        du = self.sg @ U                                                # central 1st derivative
        v = (np.linalg.norm(du[:3]) + np.linalg.norm(du[3:])) * self.fps
        t = self.n - h
        self.v[t] = v
        p = self.p
        if not self.seek_max:
            if v < self.vmin:
                self.vmin, self.tmin = v, t
            if v > self.vmin + max(p.v_margin, (p.rise - 1.0) * self.vmin):
                self.extremum = (0, self.tmin, self.vmin)
                self.seek_max, self.vmax, self.tmax = True, v, t
                return EV_VEXT
        else:
            if v > self.vmax:
                self.vmax, self.tmax = v, t
            if v < self.vmax - max(p.v_margin, (1.0 - p.fall) * self.vmax):
                self.extremum = (1, self.tmax, self.vmax)
                self.seek_max, self.vmin, self.tmin = False, v, t
                return EV_VEXT
        return 0

    # ---- 3. angles ----
    def _angles(self, p: np.ndarray, low: np.ndarray, determined: bool, plane) -> float:
        th_h = np.arctan2(np.linalg.norm(np.cross(p, low)), p @ low) if min(
            np.linalg.norm(p), np.linalg.norm(low)) > 1e-9 else 0.0
        if self.n > 0 and np.linalg.norm(p) > 1e-9:
            u = p / np.linalg.norm(p)
            c = np.cross(self.u_prev, u)
            self.cross_ema = 0.9 * self.cross_ema + (1.0 if c @ self.cross_ema >= 0 else -1.0) * c
            axis = plane[:3] if determined else self.cross_ema
            if np.linalg.norm(axis) > 1e-12:
                axis = axis / np.linalg.norm(axis)
                if self.normal is not None and axis @ self.normal < 0:
                    axis = -axis
                self.normal = axis
            if self.normal is not None:   # signed rotation about n between the projections
                n = self.normal
                b0, b1 = self.u_prev - (self.u_prev @ n) * n, u - (u @ n) * n
                self.theta_root += np.arctan2(np.cross(b0, b1) @ n, b0 @ b1)
        if np.linalg.norm(p) > 1e-9:
            self.u_prev = p / np.linalg.norm(p)
        return th_h

    # ---- 4. low-pass, de-mean, RLS AR(2), d(t), s(t), peaks ----
    def _ar(self, x: np.ndarray) -> int:
        y = np.empty(2)
        for c in range(2):
            if self.n == 0:
                self.zi[c] = lfilter_zi(self.b, self.a) * x[c]
                self.mean[c] = x[c]
            out, self.zi[c] = lfilter(self.b, self.a, [x[c]], zi=self.zi[c])
            self.mean[c] += self.a_mean * (out[0] - self.mean[c])
            y[c] = out[0] - self.mean[c]
        self.ys.append(y)
        self.d = 0.0
        if self.n >= 2:
            phi = np.concatenate([self.ys[-2], self.ys[-3]])           # [y(t−1); y(t−2)]
            prev = self.Theta.copy()
            Pphi = self.P @ phi
            den = self.p.lam + phi @ Pphi
            self.Theta = self.Theta + np.outer(Pphi / den, y - self.Theta.T @ phi)
            P = (self.P - np.outer(Pphi, Pphi) / den) / self.p.lam
            P = 0.5 * (P + P.T)
            tr = np.trace(P)
            self.P = P * (self.p.trace_max / tr) if tr > self.p.trace_max else P
            self.d = float(np.mean((self.Theta - prev) ** 2))
        s = 0.0
        if self.n >= 4:
            k = self.s_p / (self.p.lam_d + self.s_p)
            self.s_est += k * (self.d - self.s_est)
            self.s_p = (1.0 - k) * self.s_p / self.p.lam_d
            s = self.s_est
        self.s.append(s)
        self.s_mean += self.a_smean * (s - self.s_mean)
        L = self.p.peak_lag
        t0 = self.n - L
        if t0 >= 4 + L:
            v = self.s[t0]     # a local maximum: above the L frames before, not below the L after
            if (v > self.p.peak_floor and v > self.p.peak_rel * self.s_mean
                    and max(self.s[t0 - L:t0]) < v and max(self.s[t0 + 1:t0 + L + 1]) <= v):
                self.peak_t = t0
                return EV_PEAK
        return 0

    def step(self, joints: np.ndarray) -> int:
        vec = limb_vectors(joints, self.limb)
        if vec is None:
            return EV_MISSING
        p, low = vec
        ev, determined, plane = self._planes(p)
        self.units.append(np.concatenate([_unit(p), _unit(low)]))
        ev |= self._speed()
        th_h = self._angles(p, low, determined, plane)
        ev |= self._ar(np.array([self.theta_root, th_h]))
        self.n += 1
        return ev
