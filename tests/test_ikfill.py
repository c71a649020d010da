"""Rigid pelvis / thorax fit (streamer.pose.ikfill): the kernel against a known pose, and hidden hips tracked."""
import numpy as np
from _kit import make_cams, motion, observe

from streamer.messages import FLAG_PREDICTED
from streamer.pose.estimator import PoseEstimator
from streamer.pose.ik import IKParams
from streamer.pose.ikfill import BODY, _rodrigues, body_frame, fit_rigid
from streamer.skeleton import JOINT_INDEX as JI


def _pose(rng):
    return _rodrigues(rng.normal(0, 0.8, 3)), rng.normal(0, 1.0, 3)


def test_fit_rigid_recovers_the_pose_from_a_point_rays_and_distances():
    rng = np.random.default_rng(1)
    for _ in range(20):
        tmpl = rng.normal(0, 0.1, (3, 3))
        R, t = _pose(rng)
        X = tmpl @ R.T + t
        n = len(tmpl)
        pts, pt_w = np.zeros((n, 3)), np.zeros(n)
        pts[0], pt_w[0] = X[0], 1.0                                  # one point (3)
        ro, rd, ray_w = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
        for i in (1, 2):                                             # two rays (2 + 2)
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            ro[i], rd[i], ray_w[i] = X[i] - 2.0 * d, d, 1.0
        nb, nb_len, nb_w = np.zeros((n, 3)), np.zeros(n), np.zeros(n)
        for i in (1, 2):                                             # two distances (2)
            nb[i] = X[i] + rng.normal(0, 0.3, 3)
            nb_len[i], nb_w[i] = np.linalg.norm(X[i] - nb[i]), 1.0
        # start 0.1 rad / 3 cm off, priors negligible: 9 constraints ≥ 6 unknowns
        R0 = _rodrigues(rng.normal(0, 0.06, 3)) @ R
        t0 = t + rng.normal(0, 0.02, 3)
        Rf, tf = fit_rigid(tmpl, R0, t0, t0, pts, pt_w, ro, rd, ray_w, nb, nb_len, nb_w, 1e-9, 1e-9, 0.0, 30)
        assert np.abs(tmpl @ Rf.T + tf - X).max() < 1e-5
        assert np.abs(Rf @ Rf.T - np.eye(3)).max() < 1e-9


def test_body_frame_axes():
    P = np.full((16, 3), np.nan)
    P[JI["l_hip"]], P[JI["r_hip"]], P[JI["pelvis"]] = [0.1, 0, 1], [-0.1, 0, 1], [0.0, 0.01, 1.05]
    R, t = body_frame(P, BODY, True)
    assert np.allclose(t, [0, 0, 1]) and np.allclose(R[:, 0], [1, 0, 0])
    assert np.allclose(R @ R.T, np.eye(3)) and np.allclose(R[:, 2], np.array([0, 0.01, 0.05]) / np.hypot(0.01, 0.05))
    assert np.linalg.det(R) > 0


def _descent(T=90, drop=0.25):
    """Slow test motion (its swings at 1/5 speed: a turn ≤ 0.03 rad per frame) with the whole body
    lowered by ``drop`` m (smoothly, up to 1.2 cm per frame) over frames 40–70."""
    rng = np.random.default_rng(5)
    X = motion(rng, T=T, fps=150.0)
    s = np.clip((np.arange(T) - 40) / 30.0, 0, 1)
    X[:, :, 2] -= drop * (3 * s ** 2 - 2 * s ** 3)[:, None]
    return make_cams(2), X, rng


def _run(cams, X, uv, fit):
    pe = PoseEstimator(cams, params=IKParams(pelvis_fit=fit, thorax_fit=fit))
    out = [pe.update(uv[k], stamp_ns=k, frame_index=k) for k in range(len(X))]
    return out, np.stack([o.joints for o in out]).astype(float)


HIPS = [JI["l_hip"], JI["r_hip"]]


def test_hidden_hips_stay_valid_on_the_knees_and_chest():
    cams, X, rng = _descent()
    uv = observe(cams, X, rng, sigma=0.3)
    hidden = [JI["pelvis"], *HIPS]
    uv[40:72][:, :, hidden] = np.nan                               # both views, ~1 s
    out, J = _run(cams, X, uv, True)
    # the rigid pelvis on the knees (thigh lengths) and the chest (lower spine) stays valid for
    # as long as those are seen (a per-joint prediction goes missing after max_predict frames)
    assert all(o.valid[hidden].all() and (o.flags[hidden] == FLAG_PREDICTED).all() for o in out[40:72])
    e = np.linalg.norm(J[40:72][:, HIPS] - X[40:72][:, HIPS], axis=-1)
    assert e.max() < 0.05 and e.mean() < 0.025
    _, J0 = _run(cams, X, uv, False)
    assert not np.isfinite(J0[60:72][:, HIPS]).any()


def test_hidden_legs_and_hips_follow_the_chest_down():
    cams, X, rng = _descent()
    uv = observe(cams, X, rng, sigma=0.3)
    hidden = [JI[n] for n in ("pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_foot", "r_foot")]
    uv[44:58][:, :, hidden] = np.nan                               # the body drops ~ 13 cm meanwhile
    dz = {}
    for fit in (True, False):
        out, J = _run(cams, X, uv, fit)
        assert all(o.valid[HIPS].all() for o in out[44:58])
        dz[fit] = np.abs(J[44:58][:, HIPS, 2] - X[44:58][:, HIPS, 2])
    # only the chest's lower-spine sphere pins the pelvis: it goes down with the chest, while
    # the per-joint prediction (decaying velocity) stays behind
    assert dz[True].mean() < 0.6 * dz[False].mean() and dz[True].max() < 0.6 * dz[False].max()


def test_hidden_chest_and_neck_stay_on_the_thorax():
    cams, X, rng = _descent(drop=0.0)
    uv = observe(cams, X, rng, sigma=0.3)
    hidden = [JI["chest"], JI["neck"]]
    uv[40:72][:, :, hidden] = np.nan                               # both views, ~1 s
    out, J = _run(cams, X, uv, True)
    # the thorax template (learned while all four were seen) on the shoulders, with the chest at
    # the lower spine from the pelvis and the neck at its length from the head
    assert all(o.valid[hidden].all() and (o.flags[hidden] == FLAG_PREDICTED).all() for o in out[40:72])
    e = np.linalg.norm(J[40:72][:, hidden] - X[40:72][:, hidden], axis=-1)
    assert e.max() < 0.035 and e.mean() < 0.012
    L = np.linalg.norm(J[40:72, JI["l_shoulder"]] - J[40:72, JI["chest"]], axis=-1)
    assert np.abs(L - np.linalg.norm(X[40:72, JI["l_shoulder"]] - X[40:72, JI["chest"]], axis=-1)).max() < 0.003


def test_reset_keeps_the_template_unless_bones_are_reset():
    cams, X, rng = _descent(T=40, drop=0.0)
    uv = observe(cams, X, rng, sigma=0.3)
    pe = PoseEstimator(cams)
    for k in range(40):
        pe.update(uv[k], stamp_ns=k, frame_index=k)
    shape = pe.thorax.shape.copy()
    pe.reset(bones=False)                      # upstream restart: motion state only
    assert pe.thorax.R is None and pe.pelvis.R is None and np.array_equal(pe.thorax.shape, shape)
    # the learned thorax template is the true one (all four joints rigid in this motion)
    L = np.linalg.norm(shape[2] - shape[3])
    assert abs(L - np.linalg.norm(X[0, JI["l_shoulder"]] - X[0, JI["r_shoulder"]])) < 0.002
    pe.reset()
    assert pe.thorax.shape is None
