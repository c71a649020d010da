"""Body proportions of the ``frames`` features: every performer mapped onto reference proportions."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from streamer.errors import ConfigError
from streamer.io.clips import Clip
from streamer.recognise.frames.features import FeatureParams, FrameFeatures, clip_features
from streamer.recognise.frames.proportions import bone_ratios, reference_bones
from streamer.skeleton import JOINT_INDEX as J
from streamer.skeleton import rescaled


def _kick(seed=0, T=150):
    from streamer.synth.motion import generate_action, random_performer
    rng = np.random.default_rng(seed)
    c = generate_action("kick", random_performer(rng), rng).to_clip()
    return np.asarray(c.joints, np.float64)[:T], float(c.fps)


#: a child against an adult: shorter legs and forearms for the torso, a larger head, narrower hips
CHILD = np.ones(16)
for _n, _k in (("l_knee", 0.75), ("l_foot", 0.8), ("r_knee", 0.75), ("r_foot", 0.8), ("l_elbow", 0.9),
               ("r_elbow", 0.9), ("l_hand", 0.85), ("r_hand", 0.85), ("head", 1.4), ("l_hip", 0.8), ("r_hip", 0.8)):
    CHILD[J[_n]] = _k


def test_features_do_not_depend_on_body_proportions():
    """With reference proportions the child-proportioned performance gives the adult's features
    frame for frame; as seen (no reference) the position features differ by a lot."""
    j, fps = _kick()
    small = rescaled(j, CHILD)
    ref = FeatureParams(bones=reference_bones([Clip(joints=j, fps=fps)]))
    np.testing.assert_allclose(clip_features(small, fps, ref), clip_features(j, fps, ref), atol=1e-9)
    seen = np.abs(clip_features(small, fps) - clip_features(j, fps)).max()
    assert seen > 0.1, seen


def test_reference_is_the_median_of_the_clips_and_mapping_onto_it_rescales_each_bone():
    j, fps = _kick()
    r = bone_ratios(j)
    assert r[0] == 0 and np.all(r[1:] > 0)
    np.testing.assert_allclose(bone_ratios(rescaled(j, CHILD))[1:] / r[1:], CHILD[1:] / 1.0, rtol=1e-9)
    clips = [Clip(joints=rescaled(j, np.full(16, k)), fps=fps) for k in (0.9, 1.0, 1.3)]
    clips.append(Clip(joints=np.full_like(j, np.nan), fps=fps))           # no torso: not counted
    np.testing.assert_allclose(reference_bones(clips), np.round(r, 4), atol=1e-4)
    assert reference_bones([clips[-1]]) == ()
    # a performer mapped onto doubled limbs: in the features, the hand twice as far from the shoulder
    big = np.where(np.isin(np.arange(16), [J["r_elbow"], J["r_hand"]]), 2 * r, r)
    f = FrameFeatures(fps, FeatureParams(bones=tuple(big)))
    f.batch(j)
    sh, ha = f.canon[J["r_shoulder"]], f.canon[J["r_hand"]]
    assert np.linalg.norm(ha - sh) == pytest.approx(2 * np.linalg.norm(j[-1, J["r_hand"]] - j[-1, J["r_shoulder"]]),
                                                    rel=0.15)


def test_bones_within_the_tolerance_stay_as_seen_and_others_stop_at_its_edge():
    """Tolerance 0.1: a performer 5 % longer in every limb keeps their pose exactly; a child's
    thighs (× 0.75 of the reference) are lengthened to 0.9 of it, not to it."""
    j, fps = _kick()
    p = FeatureParams(bones=reference_bones([Clip(joints=j, fps=fps)]), bone_tolerance=0.1)
    tall = rescaled(j, np.where(np.arange(16) >= J["l_shoulder"], 1.05, 1.0))
    f = FrameFeatures(fps, p)
    f.batch(tall)
    np.testing.assert_allclose(f.canon, tall[-1], atol=1e-9)
    f = FrameFeatures(fps, p)
    f.batch(rescaled(j, CHILD))
    thigh = np.linalg.norm(f.canon[J["l_knee"]] - f.canon[J["l_hip"]])
    size = np.linalg.norm(f.canon[J["neck"]] - f.canon[J["pelvis"]])
    ratio = thigh / size / p.bones[J["l_knee"]]
    assert ratio == pytest.approx(0.9, rel=0.03), ratio
    with pytest.raises(ConfigError, match="bone_tolerance"):
        FeatureParams(bone_tolerance=1.0)


def test_batch_equals_incremental_with_reference_proportions_and_missing_joints():
    j, fps = _kick(seed=3)
    j[10:14, 5] = np.nan
    j[30] = np.nan
    p = FeatureParams(bones=reference_bones([Clip(joints=j, fps=fps)]))
    live = FrameFeatures(fps, p)
    inc = np.array([live.update(x) for x in j])
    np.testing.assert_array_equal(clip_features(j, fps, p), inc)
    assert np.all(np.isfinite(inc))


def test_feature_params_bones_round_trip_and_old_models_keep_their_proportions():
    p = FeatureParams(bones=tuple(np.linspace(0, 1, 16)), bone_tolerance=0.1)
    assert FeatureParams.from_dict(p.to_dict()) == p
    old = {k: v for k, v in p.to_dict().items() if k not in ("bones", "bone_tolerance")}
    assert FeatureParams.from_dict(old).bones == ()
    older = {k: v for k, v in p.to_dict().items() if k != "bone_tolerance"}   # before the tolerance
    assert FeatureParams.from_dict(older).bone_tolerance == 0.0
    for bad in ((1.0, 2.0), tuple([0.5] * 15 + [11.0])):
        with pytest.raises(ConfigError, match="bones"):
            FeatureParams(bones=bad)
    with pytest.raises(ConfigError, match="bones"):
        FeatureParams.from_dict({"bones": "long"})


def test_training_stores_the_training_proportions_unless_told_as_seen():
    from streamer.recognise.frames.train import FramesTrainParams, train_frames
    from streamer.synth.motion import generate_action, random_performer
    rng = np.random.default_rng(4)
    clips = [generate_action(a, random_performer(rng), rng).to_clip() for a in ("kick", "squat") for _ in range(3)]
    p = FramesTrainParams(n_states=3, lda_dims=2, mmi_iters=0)
    assert train_frames(clips, 30.0, dataclasses.replace(p, proportions=False)).features == FeatureParams()
    m = train_frames(clips, 30.0, p)                                           # the default: training
    assert m.features.bones == reference_bones(clips) and len(m.features.bones) == 16
    assert m.features.size_window_s == 12.0 and m.features.bone_tolerance == 0.1


def test_a_lost_hand_follows_its_arm_and_a_lost_frame_stays_put():
    """A missing joint keeps its last offset from its parent (it moves with the body); a wholly
    missing frame leaves every joint where it was."""
    j, fps = _kick(seed=5, T=60)
    f = FrameFeatures(fps)
    f.batch(j[:30])
    offset = j[29, J["r_hand"]] - j[29, J["r_elbow"]]
    walked = j[30].copy() + np.array([0.4, 0.1, 0.0])       # the whole body 0.4 m on, the hand lost
    walked[J["r_hand"]] = np.nan
    f.update(walked)
    np.testing.assert_allclose(f.held[J["r_hand"]], walked[J["r_elbow"]] + offset, atol=1e-12)
    before = f.held.copy()
    f.update(np.full((16, 3), np.nan))
    np.testing.assert_array_equal(f.held, before)
