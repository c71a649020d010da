"""Settings tables (IK, segmentation, decoder) from configs and model files: one checker
(:func:`streamer.config.dataclass_from_dict`) for unknown keys, types and ranges."""
import pytest

from streamer.errors import ConfigError
from streamer.pose.ik import IKParams
from streamer.recognise.params import DecoderParams
from streamer.segment.params import SegmentParams


@pytest.mark.parametrize(("cls", "table", "message"), [
    (IKParams, {"hinge_max": 1.0}, "unknown ik param 'hinge_max'"),
    (IKParams, {"hinge_max_deg": "160"}, "ik param hinge_max_deg = '160' has type str, expected float"),
    (IKParams, {"hinge_max_deg": 270}, "ik param hinge_max_deg = 270.0 is out of range"),
    (IKParams, {"pelvis_fit": 1}, "ik param pelvis_fit = 1 has type int, expected bool"),
    (IKParams, {"iterations": 2.5}, "ik param iterations = 2.5 has type float, expected int"),
    (IKParams, {"max_reproj_px": float("nan")}, "out of range"),
    (IKParams, {"max_predict": -1}, "ik param max_predict = -1 is out of range"),
    (IKParams, [1, 2], "expected a table"),
    (SegmentParams, {"d_th": True}, "segmentation param d_th = True has type bool, expected float"),
    (SegmentParams, {"peak_lag": -3}, "out of range"),
    (SegmentParams, {"dth": 0.1}, "unknown segmentation param 'dth'"),
    (DecoderParams, {"lag": "2"}, "decoder param lag = '2' has type str, expected int"),
    (DecoderParams, {"min_obs": 1e9}, "type float, expected int"),
    (DecoderParams, {"decoder": "viterbi"}, "decoder 'viterbi' unknown"),
])
def test_bad_tables_are_named(cls, table, message):
    with pytest.raises(ConfigError) as e:
        cls.from_dict(table)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_good_tables_take_their_values():
    assert IKParams.from_dict({"hinge_max_deg": 150, "pelvis_fit": False}) == IKParams(hinge_max_deg=150.0, pelvis_fit=False)
    assert SegmentParams.from_dict({"speed_offset": -2, "d_th": 0.04}) == SegmentParams(speed_offset=-2, d_th=0.04)
    assert DecoderParams.from_dict({"switch_penalty": -3}) == DecoderParams(switch_penalty=-3.0)
    assert IKParams.from_dict({}) == IKParams()
