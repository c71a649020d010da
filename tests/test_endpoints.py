"""Endpoint detection of isolated clips (streamer.recognise.frames.endpoints) against clips whose
still and moving frames are known by construction."""
import numpy as np

from streamer.recognise.frames.endpoints import STILL_MARGIN_S, STILL_MIN_S, action_span, still_frames
from streamer.skeleton import JOINT_INDEX, N_JOINTS, NECK, PELVIS

FPS = 30.0


def _standing(rng, n, size=0.5, jitter=0.008):
    """(n, 16, 3) a body of pelvis–neck ``size`` m standing, with per-frame jitter [m]."""
    pose = rng.normal(0.0, 0.3 * size, (N_JOINTS, 3))
    pose[PELVIS] = [0.0, 0.0, 1.0 * size]
    pose[NECK] = pose[PELVIS] + [0.0, 0.0, size]
    return pose[None].repeat(n, 0) + rng.normal(0.0, jitter, (n, N_JOINTS, 3))


def _clip(rng, still_before=60, moving=45, still_after=75, size=0.5, jitter=0.008):
    """Still, then both arms and a leg moving at ≈ 1.5 body lengths / s, then still again."""
    j = _standing(rng, still_before + moving + still_after, size, jitter)
    t = np.arange(moving) / FPS
    for name in ("l_hand", "r_hand", "l_foot"):
        k = JOINT_INDEX[name]
        path = 0.5 * size * np.sin(2 * np.pi * 1.0 * t)[:, None] * np.array([1.0, 0.3, 0.2])
        j[still_before:still_before + moving, k] += path
        j[still_before + moving:, k] += path[-1]
    return j


def test_the_span_is_the_motion_with_the_margin_either_side():
    rng = np.random.default_rng(0)
    j = _clip(rng)
    a, b = action_span(j, FPS)
    m = round(STILL_MARGIN_S * FPS)
    # the 0.5 s moving average spreads the motion by a quarter second (8 frames) either way
    assert 60 - m - 9 <= a <= 60 - m + 1, a
    assert 105 + m - 1 <= b <= 105 + m + 9, b
    s = still_frames(j, FPS)
    assert s[:40].all() and s[-50:].all() and s[70:95].sum() <= 3   # (the turns of the swing may be slow)


def test_a_rest_shorter_than_the_minimum_is_the_clips_own():
    rng = np.random.default_rng(4)
    short = round(0.8 * STILL_MIN_S * FPS)                       # 0.8 s of rest before, 2.5 s after
    a, b = action_span(_clip(rng, still_before=short), FPS)
    assert a == 0 and b < short + 45 + 75 - 30, (a, b)
    j = _clip(rng, still_after=short)                            # 2 s before, 0.8 s after
    a, b = action_span(j, FPS)
    assert a > 20 and b == len(j), (a, b)


def test_a_twitch_in_the_standing_is_no_action():
    """Absolute Kinect jitter (1 cm) on a child-sized body, and a 0.2 s twitch of both hands in
    the standing before the action: the ends are still trimmed."""
    rng = np.random.default_rng(7)
    j = _clip(rng, still_before=90, size=0.3, jitter=0.01)
    j[20:26, [JOINT_INDEX["l_hand"], JOINT_INDEX["r_hand"]]] += 0.1
    a, b = action_span(j, FPS)
    assert 90 - 20 <= a <= 90 and b < len(j) - 30, (a, b)


def test_a_child_stands_as_still_and_moves_as_much_in_its_own_lengths():
    rng = np.random.default_rng(1)
    adult, child = action_span(_clip(rng), FPS), action_span(_clip(rng, size=0.3, jitter=0.005), FPS)
    assert abs(adult[0] - child[0]) <= 3 and abs(adult[1] - child[1]) <= 3, (adult, child)


def test_glitching_joints_are_no_motion():
    rng = np.random.default_rng(2)
    j = _standing(rng, 120)
    for name in ("r_hand", "r_elbow"):                 # a whole forearm thrown 40 cm every 7th frame
        j[3::7, JOINT_INDEX[name]] += 0.4
    assert still_frames(j, FPS).all()
    assert action_span(j, FPS) == (0, 120)             # never moves: the whole clip


def test_a_one_arm_action_is_motion():
    rng = np.random.default_rng(5)
    j = _standing(rng, 150)
    w = 2 * np.pi * np.arange(45) / 45                 # one circle in 1.5 s, back where it began
    for name, r in (("r_hand", 0.25), ("r_elbow", 0.12)):  # only the right forearm moves
        j[60:105, JOINT_INDEX[name]] += r * np.stack([np.cos(w) - 1, np.sin(w), 0 * w], 1)
    s = still_frames(j, FPS)
    assert s[:40].all() and s[-30:].all() and not s[66:100].any()


def test_missing_joints_hold_and_degenerate_clips_are_whole():
    rng = np.random.default_rng(3)
    j = _clip(rng)
    gappy = j.copy()
    gappy[10:20, JOINT_INDEX["l_hand"]] = np.nan       # lost while still: no motion made of it
    gappy[:5, JOINT_INDEX["r_foot"]] = np.nan          # not seen at first
    assert action_span(gappy, FPS) == action_span(j, FPS)
    late = j.copy()
    late[:5] = np.nan                                  # the body picked up late: no jump into view
    assert action_span(late, FPS) == action_span(j, FPS)
    assert action_span(np.zeros((0, N_JOINTS, 3)), FPS) == (0, 0)
    assert action_span(np.full((10, N_JOINTS, 3), np.nan), FPS) == (0, 10)
    assert action_span(j[:1], FPS) == (0, 1)


def test_the_idle_transform_of_eval_robustness_is_trimmed_back_to_the_clip():
    """tools/eval_robustness.py's ``idle`` (2 s of standing either side) keeps the clip in the middle;
    the endpoint detection finds the clip again (within the smoothing and the margin)."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "tools" / "eval_robustness.py"
    spec = importlib.util.spec_from_file_location("eval_robustness", path)
    er = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(er)
    rng = np.random.default_rng(6)
    j = _clip(rng, still_before=6, still_after=6, jitter=0.0)
    x = er.idle(j, FPS, rng)
    n = round(2.0 * FPS)
    assert x.shape == (len(j) + 2 * n, N_JOINTS, 3)
    np.testing.assert_array_equal(x[n:n + len(j)], j)
    assert np.abs(x[:n] - j[0]).max() < 0.05 and np.abs(x[-n:] - j[-1]).max() < 0.05
    a, b = action_span(x, FPS)
    m = round(STILL_MARGIN_S * FPS)
    assert n - m - 9 <= a <= n and n + len(j) <= b <= n + len(j) + m + 9, (a, b)


def _final(unit, start, end, fps=FPS, final=True):
    from streamer.messages import ActionLabel
    ns = 1e9 / fps
    return ActionLabel(stamp_ns=int(end * ns), unit_index=unit, start_frame=start, end_frame=end,
                       start_ns=int(start * ns), end_ns=int(end * ns), label="kick", final=final,
                       classes=("kick",), posterior=np.ones(1), log_likelihood=np.zeros(1))


def test_still_ends_cut_a_streamed_unit_and_its_revision_keeps_the_start():
    """A unit decoded over 2 s of standing, 1.5 s of motion and 2.5 s of standing: its final label
    starts and ends next to the motion, as the isolated clip's span; the revision keeps the first
    final's start, a revision with the same extent is dropped, provisional labels pass."""
    from streamer.recognise.frames.endpoints import StillEnds
    rng = np.random.default_rng(0)
    j = _clip(rng)
    ends = StillEnds(FPS)
    for f in range(len(j)):
        ends.add(1000 + f, j[f])
    a, b = action_span(j, FPS)
    early = ends.trim(_final(3, 1000, 1000 + 95))          # published while the unit goes on
    assert early.start_frame == 1000 + a and early.end_frame == 1000 + 95      # no still end yet
    assert early.start_ns == int(early.start_frame * 1e9 / FPS)
    rev = ends.trim(_final(3, 1000, 1000 + len(j)))        # its revision when the unit closes
    assert (rev.start_frame, rev.end_frame) == (1000 + a, 1000 + b) and rev.unit_index == 3
    assert ends.trim(_final(3, 1000, 1000 + len(j) - 2)) is None       # the same extent again
    prov = _final(4, 1000, 1000 + len(j), final=False)
    assert ends.trim(prov) is prov
    moving = ends.trim(_final(5, 1000 + 60, 1000 + 105))   # a unit that is all motion: as it is
    assert (moving.start_frame, moving.end_frame) == (1060, 1105)


def test_still_ends_without_the_frames_leave_a_label_as_it_is():
    from streamer.recognise.frames.endpoints import StillEnds
    rng = np.random.default_rng(1)
    j = _clip(rng)
    ends = StillEnds(FPS, keep_s=3.0)                      # holds the last 90 frames only
    for f in range(len(j)):
        ends.add(f, j[f])
    lab = ends.trim(_final(0, 0, len(j)))                  # its start is gone: nothing to cut there
    assert lab.start_frame == 0
    ends.add(500, j[0])                                    # a new run of frames: the old ones go
    lab = ends.trim(_final(1, 60, 150))
    assert (lab.start_frame, lab.end_frame) == (60, 150)


def test_trim_still_ends_is_a_checked_decoder_setting():
    import pytest

    from streamer.errors import ConfigError
    from streamer.recognise.params import DecoderParams
    assert DecoderParams().trim_still_ends and not DecoderParams.from_dict({"trim_still_ends": False}).trim_still_ends
    with pytest.raises(ConfigError, match="trim_still_ends"):
        DecoderParams.from_dict({"trim_still_ends": "yes"})


def test_still_ends_keep_their_own_copy_of_each_frame():
    from streamer.recognise.frames.endpoints import StillEnds
    j = _clip(np.random.default_rng(2))
    fresh, reused, buf = StillEnds(FPS), StillEnds(FPS), np.empty((N_JOINTS, 3))
    for f in range(len(j)):
        fresh.add(f, j[f].copy())
        buf[:] = j[f]                                       # a caller that fills one array per frame
        reused.add(f, buf)
    a, b = fresh.trim(_final(0, 0, len(j))), reused.trim(_final(0, 0, len(j)))
    assert (a.start_frame, a.end_frame) == (b.start_frame, b.end_frame) != (0, len(j))
