"""Model files: round trip, and ModelError for missing, corrupted, truncated, other-version files."""
import json
import zipfile

import numpy as np
import pytest

from streamer.errors import ModelError
from streamer.recognise.hmm_train import TrainParams, fit
from streamer.recognise.model import FORMAT_VERSION, Model, load_model, save_model
from streamer.recognise.params import DecoderParams
from streamer.recognise.primitives import PrimitiveModel
from streamer.recognise.units import UnitParams


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    data = {n: (rng.standard_normal((40, 4)), rng.standard_normal((40, 4)))
            for n in ("left_arm", "right_arm", "left_leg", "right_leg")}
    pm = PrimitiveModel.fit(data, [5, 5, 3, 3])
    ks = pm.n_labels()
    hmms = [fit([rng.integers(0, 3, (10, 4)) for _ in range(5)], ks, TrainParams(n_states=3, n_iter=5, seed=c))
            for c in range(2)]
    return Model(classes=("kick", "punch"), hmms=hmms, primitives=pm, fps=30.0,
                 units=UnitParams(lam=5), segment_params={"d_th": 0.03}, train_params={"states": 3},
                 decoder=DecoderParams(decoder="units", lag=5))


def test_round_trip(tmp_path, model):
    p = tmp_path / "m.npz"
    save_model(p, model)
    m = load_model(p)
    assert m.classes == model.classes and m.fps == 30.0 and m.lam == 5
    assert m.segment_params == {"d_th": 0.03} and m.decoder == DecoderParams(decoder="units", lag=5)
    obs = np.random.default_rng(1).integers(0, 3, (12, 4))
    np.testing.assert_allclose(m.bank().score(obs), model.bank().score(obs), rtol=1e-12)
    rng = np.random.default_rng(2)
    for name in ("left_arm", "right_leg"):
        for _ in range(10):
            a, b = rng.standard_normal(4), rng.standard_normal(4)
            assert m.primitives.assign(name, a, b) == model.primitives.assign(name, a, b)


def test_round_trip_descriptor_primitives(tmp_path, model):
    from streamer.segment.descriptor import DIM
    rng = np.random.default_rng(4)
    data = {n: (rng.standard_normal((40, 4)), rng.standard_normal((40, 4)), rng.standard_normal((40, DIM)))
            for n in ("left_arm", "right_arm", "left_leg", "right_leg")}
    pm = PrimitiveModel.fit(data, [5, 5, 3, 3], feature_set="descriptor", weights={"ar": 2.0})
    m0 = Model(classes=model.classes, hmms=model.hmms, primitives=pm, fps=30.0)
    save_model(tmp_path / "d.npz", m0)
    m = load_model(tmp_path / "d.npz")
    labs = []
    for name in ("left_arm", "right_leg"):
        lp, lp0 = m.primitives.limbs[name], pm.limbs[name]
        assert lp.feature_set == "descriptor"
        np.testing.assert_array_equal(lp.weights, lp0.weights)
        for _ in range(10):
            a, b, d = rng.standard_normal(4), rng.standard_normal(4), rng.standard_normal(DIM)
            labs.append(m.primitives.assign(name, a, b, d))
            assert labs[-1] == pm.assign(name, a, b, d)
    assert min(labs) >= 0 and len(set(labs)) > 1


def test_missing_file(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        load_model(tmp_path / "nope.npz")
    with pytest.raises(ModelError, match="is a directory, not a model file") as e:      # `--model DIR`
        load_model(tmp_path)
    assert "the .npz file `streamer train --out MODEL.npz` wrote" in e.value.remedy


def test_corrupted_and_truncated(tmp_path, model):
    p = tmp_path / "m.npz"
    save_model(p, model)
    raw = p.read_bytes()
    (tmp_path / "t.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelError, match="corrupted or truncated"):
        load_model(tmp_path / "t.npz")
    (tmp_path / "g.npz").write_bytes(b"garbage" * 100)
    with pytest.raises(ModelError, match="is not a model file"):
        load_model(tmp_path / "g.npz")


PIPE = """
[[nodes]]
id = "tick"
kind = "ticker"
params = {{ payload = "joints" }}
[[nodes]]
id = "recognise"
kind = "recognise"
params = {{ model = "{model}" }}
inputs = {{ joints = "tick/out" }}
"""


@pytest.mark.parametrize("bad", ["truncated.npz", "pipe.toml"])
def test_plan_names_an_unreadable_model_not_the_wiring(tmp_path, capsys, bad):
    """A truncated frames model (or a .toml given as model =) was read as a segments model:
    `streamer plan` said "kind 'recognise' has no input 'joints' — its inputs are: segments"."""
    from pathlib import Path

    from streamer.cli import main
    from streamer.recognise.model import model_feature_set
    raw = (Path(__file__).resolve().parents[1] / "configs" / "model-default.npz").read_bytes()
    (tmp_path / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    (tmp_path / "pipe.toml").write_text(PIPE.format(model=bad))
    with pytest.raises(ModelError, match="corrupted or truncated" if bad.endswith(".npz") else "is not a model file"):
        model_feature_set(tmp_path / bad)
    assert main(["plan", str(tmp_path / "pipe.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "has no input" not in err and str(tmp_path / bad) in err, err
    assert "node 'recognise'.params" in err and ("copy it again" in err), err


def test_plan_names_an_unreadable_segment_model(tmp_path, capsys):
    """The segment node read its model only at open: `streamer plan` passed a truncated one and
    `streamer run` failed once every other node had warmed up."""
    from pathlib import Path

    from streamer.cli import main
    raw = (Path(__file__).resolve().parents[1] / "configs" / "model-descriptor.npz").read_bytes()
    (tmp_path / "bad.npz").write_bytes(raw[:3000])
    (tmp_path / "pipe.toml").write_text(PIPE.replace('"recognise"', '"segment"').format(model="bad.npz"))
    assert main(["plan", str(tmp_path / "pipe.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "node 'segment'.params" in err and "corrupted or truncated" in err, err


def _rewrite(src, dst, change):
    with np.load(src) as z:
        d = {k: z[k] for k in z.files}
    change(d)
    np.savez(dst, **d)


def test_other_version_and_inconsistent(tmp_path, model):
    p = tmp_path / "m.npz"
    save_model(p, model)

    def bump(d):
        meta = json.loads(str(d["meta"]))
        meta["format_version"] = FORMAT_VERSION + 1
        d["meta"] = np.array(json.dumps(meta))
    _rewrite(p, tmp_path / "v.npz", bump)
    with pytest.raises(ModelError, match=f"format version {FORMAT_VERSION + 1}"):
        load_model(tmp_path / "v.npz")

    _rewrite(p, tmp_path / "k.npz", lambda d: d.pop("hmm_transmat"))
    with pytest.raises(ModelError, match="inconsistent"):
        load_model(tmp_path / "k.npz")
    _rewrite(p, tmp_path / "n.npz", lambda d: d.pop("meta"))
    with pytest.raises(ModelError, match="metadata"):
        load_model(tmp_path / "n.npz")
    assert zipfile.is_zipfile(p)


def test_decoder_params_from_a_file_are_checked(tmp_path, model):
    """Unknown or out-of-range decoder settings in a model file → ModelError naming them; keys
    missing in an older file take the one set of defaults."""
    import json
    import zipfile

    from streamer.errors import ModelError
    p = tmp_path / "m.npz"
    save_model(p, model)

    def with_decoder(dec, name):
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays["meta"]))
        meta["decoder"] = dec
        arrays["meta"] = np.array(json.dumps(meta))
        out = tmp_path / name
        np.savez(out, **arrays)
        return out

    assert load_model(with_decoder({"lag": 3}, "old.npz")).decoder == DecoderParams(lag=3)
    with pytest.raises(ModelError, match="unknown decoder param 'lagg'"):
        load_model(with_decoder({"lagg": 3}, "typo.npz"))
    with pytest.raises(ModelError, match="min_obs = -1"):
        load_model(with_decoder({"min_obs": -1}, "range.npz"))
    with pytest.raises(ModelError, match="decoder 'viterbi' unknown"):
        load_model(with_decoder({"decoder": "viterbi"}, "kind.npz"))
    assert zipfile.is_zipfile(p)
