"""The numba per-frame segmentation kernel (streamer.segment.step.limb_step) against a plain
NumPy/SciPy re-statement of the method (tests/_segref.py), frame by frame over whole
trajectories: the same events on the same frames, the same angles, AR(2) parameters, RLS
covariance, change signal and speed to rounding."""
from __future__ import annotations

import numpy as np
import pytest
from _segref import RefLimbStep

from streamer.segment.params import SegmentParams
from streamer.segment.planes import scatter_of
from streamer.segment.state import FS_D, FS_THETA_ROOT, LimbState
from streamer.segment.step import EV_EXIT, EV_MISSING, EV_PEAK, EV_VEXT, limb_step
from streamer.skeleton import JOINT_INDEX, LIMBS

FPS = 30.0


def _compare(joints: np.ndarray, params: SegmentParams, fps: float = FPS) -> dict[str, int]:
    """Drive kernel and reference over ``joints`` (T, 16, 3) for every limb: events compared on
    every frame, the continuous state collected and compared at the end; returns event counts."""
    counts = {"exit": 0, "peak": 0, "vext": 0, "missing": 0, "frames": 0}
    for limb in LIMBS:
        st, ref = LimbState(params, fps), RefLimbStep(limb, fps, params)
        got, want = [], []      # per frame: θ_root, y (2), Θ (8), d, s, units (6), scaled P (16)
        for t, j in enumerate(np.ascontiguousarray(joints, np.float64)):
            ev = limb_step(j, limb.root, limb.hinge, limb.end, st.ib, st.fb, st.hist)
            ev_ref = ref.step(j)
            where = f"{limb.name} frame {t}"
            assert ev == ev_ref, f"{where}: events {ev:05b} (kernel) vs {ev_ref:05b} (reference)"
            assert st.n == ref.n, where
            if ev & EV_MISSING:
                counts["missing"] += 1
                continue
            counts["frames"] += 1
            n, h = ref.n - 1, (ref.n - 1) % params.history
            scale = max(1.0, np.abs(ref.P).max())      # P grows while a limb rests (up to trace_max)
            got.append(np.concatenate([[st.fb[FS_THETA_ROOT]], st.hist_x[h], st.theta.ravel(),
                                       [st.fb[FS_D], st.hist_s[h]], st.hist_u[h], st.P.ravel() / scale]))
            want.append(np.concatenate([[ref.theta_root], ref.ys[n], ref.Theta.ravel(), [ref.d, ref.s[n]],
                                        ref.units[n], ref.P.ravel() / scale]))
            if ev & EV_EXIT:
                counts["exit"] += 1
                assert st.exit_span == ref.exit_span, where
                np.testing.assert_allclose(st.closed_s, scatter_of(ref.closed), rtol=1e-9, atol=1e-12,
                                           err_msg=where)
            if ev & EV_PEAK:
                counts["peak"] += 1
                assert st.peak_t == ref.peak_t, where
            if ev & EV_VEXT:
                counts["vext"] += 1
                assert st.extremum[:2] == ref.extremum[:2], where
        got, want = np.array(got), np.array(want)
        # d(t) and s(t) are tiny (1e-8 … 1e-3): relative; the rest: angles rad, unit vectors, P/max|P|
        np.testing.assert_allclose(got[:, 11:13], want[:, 11:13], rtol=1e-6, atol=1e-15, err_msg=limb.name)
        np.testing.assert_allclose(np.delete(got, [11, 12], axis=1), np.delete(want, [11, 12], axis=1),
                                   rtol=1e-7, atol=1e-9, err_msg=limb.name)
        ts = [t for t in sorted(ref.v) if t > st.n - params.history]    # the speed still in the history
        np.testing.assert_allclose(st.hist_v[np.array(ts, int) % params.history], [ref.v[t] for t in ts],
                                   rtol=1e-7, atol=1e-9, err_msg=limb.name)
    return counts


def _session(seed: int) -> np.ndarray:
    from streamer.synth.motion import corrupt, generate_session, random_performer, random_script
    rng = np.random.default_rng(seed)
    s = generate_session(random_script(rng, 8), random_performer(rng), rng)
    j = corrupt(s.joints, rng, noise_mm=3.0)
    j[120:131, JOINT_INDEX["l_hand"]] = np.nan           # a gap: the left arm reports missing frames
    return j


@pytest.mark.parametrize("name,params", [("default", SegmentParams()), ("seed", SegmentParams.seed())])
def test_kernel_matches_numpy_reference_on_a_session(name, params):
    c = _compare(_session(31), params)
    # every path was exercised: plane exits, speed extrema (default cues) / AR peaks, missing frames
    assert c["exit"] >= 8 and c["missing"] == 11 and c["frames"] > 1200, c
    assert (c["vext"] >= 20) if params.cues & 4 else (c["peak"] >= 20), c


def test_kernel_matches_numpy_reference_on_real_mocap(shared_data):
    """HDM05 motion capture (real performers: kicks and squats), resampled to 30 fps."""
    from streamer.io.importers import load_asf_amc
    root = shared_data / "hdm05-subset11" / "train"
    clips = [load_asf_amc(p).joints for d in ("6", "10") for p in sorted((root / d).glob("*.amc"))[:2]]
    c = _compare(np.concatenate(clips), SegmentParams(cues=7))
    assert c["exit"] >= 4 and c["peak"] >= 10 and c["vext"] >= 20, c
