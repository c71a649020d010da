"""Joints records → the session's frame grid (a kernel of :mod:`streamer.export.session`)."""
from __future__ import annotations

import numpy as np

from streamer.skeleton import N_JOINTS


def joints_array(rows: list[dict]) -> tuple[np.ndarray, float, int, int]:
    """Joints records (``frame_index``, ``stamp_ns``, ``joints``, ``valid`` or None) → (T, 16, 3)
    with NaN rows for missing frames and NaN joints where not ``valid``, fps (the median over
    the records' steps; 30 without one), t0_ns, first frame index."""
    rows = sorted(rows, key=lambda d: d["frame_index"])
    fi = np.array([d["frame_index"] for d in rows], np.int64)
    ns = np.array([d["stamp_ns"] for d in rows], np.int64)
    keep = np.r_[True, np.diff(fi) > 0]                      # duplicate frame indices: first wins
    rows, fi, ns = [r for r, k in zip(rows, keep) if k], fi[keep], ns[keep]
    df = np.diff(fi)
    fps = float(np.median(1e9 * df / np.maximum(np.diff(ns), 1))) if len(fi) > 1 else 30.0
    if not np.isfinite(fps) or fps <= 0:
        fps = 30.0
    out = np.full((int(fi[-1] - fi[0]) + 1, N_JOINTS, 3), np.nan)
    for r, f in zip(rows, fi - fi[0]):
        j = np.asarray(r["joints"], np.float64).reshape(N_JOINTS, 3)
        if r.get("valid") is not None:
            j = np.where(np.asarray(r["valid"], bool)[:, None], j, np.nan)
        out[f] = j
    return out, fps, int(ns[0]), int(fi[0])
