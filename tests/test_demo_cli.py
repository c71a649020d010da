"""``streamer demo --dir DIR`` never renders over a recording it did not write (the session guide
suggests copying one's own recording to ``configs/recordings/session.mcap``, the demo's
``--dir configs/recordings`` too), and a taken ``--view-port`` is one line naming that option."""
from __future__ import annotations

import os
import socket

import pytest

from streamer.cli import main
from streamer.commands.demo import _identity


def test_demo_does_not_render_over_a_recording_it_did_not_write(tmp_path, capsys):
    mine = tmp_path / "session.mcap"
    mine.write_bytes(b"my capture session")
    assert main(["demo", "--dir", str(tmp_path), "--units", "2"]) == 2
    err = capsys.readouterr().err
    assert "was not rendered by streamer demo" in err and "--fresh" in err and "Traceback" not in err
    assert mine.read_bytes() == b"my capture session"
    # a demo session replaced by another file since: refused too
    (tmp_path / "session.args").write_text(f"units=2 seed=1\n{_identity(mine)}")
    mine.write_bytes(b"a longer recording put in its place")
    assert main(["demo", "--dir", str(tmp_path), "--units", "2"]) == 2
    assert "replaced since" in capsys.readouterr().err and mine.read_bytes().startswith(b"a longer")


def test_a_taken_view_port_names_the_demo_option(tmp_path, capsys):
    session = tmp_path / "session.mcap"
    session.write_bytes(b"rendered")
    os.utime(session, ns=(1, 1))
    (tmp_path / "session.args").write_text(f"units=2 seed=1\n{_identity(session)}")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["demo", "--dir", str(tmp_path), "--units", "2", "--view", "--view-port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"--view-port {port} is taken" in err and "pass another --view-port" in err
    assert session.read_bytes() == b"rendered"


class _Rendered(Exception):
    pass


def test_demo_re_renders_its_own_session(tmp_path, monkeypatch):
    """synth refuses an existing OUT; the demo passes --overwrite for a session its stamp says it wrote."""
    import streamer.commands.synth as synth

    session = tmp_path / "session.mcap"
    session.write_bytes(b"rendered by the demo")
    (tmp_path / "session.args").write_text(f"units=3 seed=1\n{_identity(session)}")

    def render(*a, **k):
        raise _Rendered

    monkeypatch.setattr(synth, "write_session", render)
    with pytest.raises(_Rendered):                     # units changed → re-rendered, not refused
        main(["demo", "--dir", str(tmp_path), "--units", "2"])
