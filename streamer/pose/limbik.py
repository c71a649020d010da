"""Per-limb IK of :mod:`streamer.pose.ik` (steps 4–5): the seed's hinge placement on the
circle of two spheres, hinge range and root cone (:func:`solve_limb`), and the small
geometric helpers the correction shares (exact bone length, two-sphere circle, torso axis).
All positions in metres, angles in radians; ``P`` (J, 3) is modified in place."""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.skeleton import NECK, PELVIS


@njit(cache=True)
def set_length(P, a, b, l):
    """Move b along a→b so that |b − a| = l (no-op when degenerate)."""
    dx, dy, dz = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
    n = np.sqrt(dx * dx + dy * dy + dz * dz)
    if n > 1e-12:
        P[b, 0], P[b, 1], P[b, 2] = P[a, 0] + l * dx / n, P[a, 1] + l * dy / n, P[a, 2] + l * dz / n


@njit(cache=True)
def torso_down(P):
    """Unit −z axis of the torso frame (neck → pelvis); NaN if unknown."""
    d = P[PELVIS] - P[NECK]
    n = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return d / n if n > 1e-9 else np.full(3, np.nan)


@njit(cache=True)
def _unit(v):
    n = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return v / n if n > 1e-12 else np.full(3, np.nan)


@njit(cache=True)
def solve_limb(P, root, hinge, end, l1, l2, hinge_max, cone, down, target, chain, move_h=True, move_e=True):
    """Seed IK for one limb, in place: hinge placement, hinge range, root cone.

    ``chain`` (the hinge was triangulated): keep the measured directions, h = root + l1·û₁,
    e = h + l2·û₂, and rotate the lower limb in the limb plane back to ``hinge_max`` if it
    flexes further; ``move_h`` / ``move_e`` False keep the hinge / end where they are (a less
    certain root or hinge must not drag a better-measured joint; the bone-length sweeps
    already brought them close). Otherwise (hinge seen by one view or predicted) the seed's
    construction:
    clamp the reach |e − root| to [r_min, l1 + l2] and put the hinge on the circle where the
    spheres |h − root| = l1 and |h − e| = l2 meet, at the point nearest ``target`` (3,) (the
    one-view or predicted middle joint). Near a straight limb that circle moves a lot for a
    small reach error, hence chain mode for measured hinges.
    hinge_max, cone : radians; down : (3,) unit cone axis (NaN = no cone).
    """
    R = P[root].copy()
    if chain:
        u1 = _unit(P[hinge] - R)
        if not np.isfinite(u1[0]):
            return
        H = R + l1 * u1 if move_h else P[hinge].copy()
        u2 = _unit(P[end] - H)
        if not np.isfinite(u2[0]):
            u2 = u1
        lo = l2
        if not move_e:
            q = P[end] - H
            lo = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
        c = min(max(u1[0] * u2[0] + u1[1] * u2[1] + u1[2] * u2[2], -1.0), 1.0)
        if np.arccos(c) > hinge_max:
            # hinge angle θ = ∠(u1, u2) > θ_max: u2 ← cos θ_max u1 + sin θ_max w, w ⊥ u1 in the plane
            w = _unit(u2 - c * u1)
            if np.isfinite(w[0]):
                lim = hinge_max * (1.0 - 1e-7)
                u2 = np.cos(lim) * u1 + np.sin(lim) * w
        E = H + lo * u2
    else:
        E = P[end].copy()
        u = E - R
        dist = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        if dist < 1e-9:
            u = target - R
            dist = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            if dist < 1e-9:
                return
        u = u / dist
        # reach limits: straight limb l1 + l2; θ ≤ θ_max ⇔ r ≥ √(l1² + l2² + 2 l1 l2 cos θ_max)
        r_max = (l1 + l2) * (1.0 - 1e-7)
        r_min = np.sqrt(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * np.cos(hinge_max)) * (1.0 + 1e-7)
        r = min(max(dist, r_min), r_max)
        E = R + r * u
        # circle of the two spheres: centre R + a u, radius ρ
        a = (l1 * l1 - l2 * l2 + r * r) / (2.0 * r)
        rho = np.sqrt(max(l1 * l1 - a * a, 0.0))
        v = target - R
        v = v - (v[0] * u[0] + v[1] * u[1] + v[2] * u[2]) * u
        nv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if nv < 1e-12 or not np.isfinite(nv):
            # no direction from the target: any perpendicular
            v = np.array([u[1], -u[0], 0.0]) if abs(u[2]) < 0.9 else np.array([0.0, u[2], -u[1]])
            nv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        H = R + a * u + rho * v / nv
    # root cone: rotate hinge and end about the root so the upper limb is within `cone` of `down`
    if np.isfinite(down[0]) and cone < np.pi:
        up = (H - R) / l1
        c = min(max(up[0] * down[0] + up[1] * down[1] + up[2] * down[2], -1.0), 1.0)
        ang = np.arccos(c)
        if ang > cone:
            ax = np.cross(down, up)
            na = np.sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2])
            if na > 1e-12:
                ax = ax / na
                phi = cone - ang          # rotate back by (ang − cone), Rodrigues' formula
                cs, sn = np.cos(phi), np.sin(phi)
                for X in (H, E):
                    q = X - R
                    X[:] = R + q * cs + np.cross(ax, q) * sn + ax * (ax[0] * q[0] + ax[1] * q[1] + ax[2] * q[2]) * (1 - cs)
    P[hinge] = H
    P[end] = E


@njit(cache=True)
def on_circle(P, a, j, b, la, lb):
    """Put joint j at |j − a| = la, |j − b| = lb, nearest its current position (in place).

    When the spheres do not meet, j goes on the segment a–b (or beyond b) at distance la from a.
    """
    u = P[b] - P[a]
    d = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    if d < 1e-9:
        return
    u = u / d
    if d >= la + lb or d <= abs(la - lb):
        s = la if d >= la + lb or la >= lb else -la
        P[j] = P[a] + s * u
        return
    a_ = (la * la - lb * lb + d * d) / (2.0 * d)
    rho = np.sqrt(max(la * la - a_ * a_, 0.0))
    v = P[j] - P[a]
    v = v - (v[0] * u[0] + v[1] * u[1] + v[2] * u[2]) * u
    nv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if nv < 1e-12:
        return
    P[j] = P[a] + a_ * u + rho * v / nv

