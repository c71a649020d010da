"""``streamer demo``: render a synthetic two-camera session and label it live.

Everything runs for real: ``streamer synth`` renders a marker-wearing performer seen by two
virtual cameras into an MCAP recording; then a pipeline of processes (replayer standing in
for the camera → pose → segment → recognise → monitor) replays it in real time over ZeroMQ
and prints the action labels as they are decided, and at the end the unit accuracy against
the session's ground truth and the final-label latency. The recording and the pipeline
config are kept in the demo directory, so ``streamer run DIR/demo.toml`` repeats the live run
and ``streamer label DIR/session.mcap --config DIR/demo.toml`` labels it offline.
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import os
from pathlib import Path

from nodes import KINDS
from streamer.commands._common import add_run_dir
from streamer.errors import ConfigError

HELP = "render a synthetic session and label it live through the real pipeline processes"

CONFIG_TEMPLATE = """\
# streamer demo pipeline (written by `streamer demo`; edit freely)
[pipeline]
name = "{name}"
ready_timeout_s = {ready_timeout_s:.1f}    # producers wait this long for consumers still compiling (numba, cold cache)

[[nodes]]
id = "camera"                 # the replayer stands in for the camera node: consumers keep camera/frames
kind = "replayer"
[nodes.params]
path = "{recording}"
topics = ["camera/frames", "truth/units"]
speed = {speed}

[[nodes]]
id = "pose"
kind = "pose"
[nodes.params]
calibration_from_recording = "{recording}"
[nodes.inputs]
frames = "camera/frames"

[[nodes]]
id = "segment"
kind = "segment"
[nodes.params]
model = "{segment_model}"     # its primitives label the segments (view, exports)
[nodes.inputs]
joints = "pose/joints"

[[nodes]]
id = "recognise"
kind = "recognise"
[nodes.params]
model = "{model}"
[nodes.inputs]
{recognise_input}

[[nodes]]
id = "monitor"
kind = "monitor"
[nodes.params]
provisional = {provisional}
score = true
[nodes.inputs]
labels = "recognise/labels"
truth = "camera/units"
"""

VIEW_TEMPLATE = """
[[nodes]]
id = "view"                   # the live view: open the URL it prints in a browser
kind = "view"
[nodes.params]
port = {port}
nodes = ["camera", "pose", "segment", "recognise", "monitor"]
[nodes.inputs]
joints = "pose/joints"
labels = "recognise/labels"
segments = "segment/segments"
frames = "camera/frames"
"""


READY_TIMEOUT_S = 180.0  # a cold numba cache (fresh install) takes ~20-40 s per node to compile on 2 cores


def write_config(path: str | Path, recording: str | Path, model: str | Path, *, speed: float = 1.0,
                 provisional: bool = False, name: str = "demo",
                 ready_timeout_s: float = READY_TIMEOUT_S, view_port: int | None = None) -> Path:
    """Write the demo pipeline (replayer as camera → pose → segment → recognise → monitor, and a
    live ``view`` node serving on ``view_port`` unless it is None).

    ``recording`` is written as given (relative paths are relative to the config's directory).
    """
    path = Path(path)
    rin = recognise_input(model, "pose/joints")
    text = CONFIG_TEMPLATE.format(name=name, recording=str(recording), speed=float(speed),
                                  model=Path(model).resolve(), segment_model=primitives_model(model).resolve(),
                                  provisional=str(bool(provisional)).lower(),
                                  ready_timeout_s=ready_timeout_s, recognise_input=rin)
    path.write_text(text + ("" if view_port is None else VIEW_TEMPLATE.format(port=int(view_port))))
    return path


def recognise_input(model: str | Path, joints_topic: str, comment: bool = True) -> str:
    """The recognise node's input line for ``model``: a frames model reads the skeletons on
    ``joints_topic`` (the segmenter still runs for the view and exports), a segment-based one
    the segmenter's segments; ``comment=False`` for an inline table."""
    from streamer.recognise.model import model_feature_set
    if model_feature_set(model) == "frames":
        return f'joints = "{joints_topic}"' + ("            # a frames model reads the skeletons" if comment else "")
    return 'segments = "segment/segments"'


def default_model() -> Path:
    """The shipped recognition model (a ``frames`` model of the synthetic world's eight actions)."""
    return Path(__file__).resolve().parents[2] / "configs" / "model-default.npz"


def descriptor_model() -> Path:
    """The shipped segment-based (``descriptor``) model: the report's recogniser, and the limb
    primitives the segment node labels segments with."""
    return Path(__file__).resolve().parents[2] / "configs" / "model-descriptor.npz"


def primitives_model(model: str | Path) -> Path:
    """The segment node's model beside recognition model ``model``: the model itself when it is
    segment-based (its own primitives), else :func:`descriptor_model` (a frames model has none)."""
    from streamer.recognise.model import model_feature_set
    return Path(model) if model_feature_set(model) != "frames" else descriptor_model()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dir", help="where to keep the recording and config (default: ~/.cache/streamer/demo)")
    p.add_argument("--units", type=int, default=8, help="number of random action units in the session")
    p.add_argument("--seed", type=int, default=1, help="random seed of the session")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed (1 = real time)")
    p.add_argument("--model", help="model file (default: configs/model-default.npz)")
    p.add_argument("--provisional", action="store_true", help="also print provisional labels")
    p.add_argument("--seconds", type=float, help="stop this many seconds after every node is started and ready (warm-up excluded)")
    p.add_argument("--fresh", action="store_true",
                   help="render the session again even if it exists (also over a session.mcap the demo did not write)")
    p.add_argument("--view", action="store_true",
                   help="also serve the live view (skeleton, labels, timeline) on http://127.0.0.1:PORT/")
    p.add_argument("--view-port", type=int, default=8765, metavar="PORT", help="port of the live view (default 8765)")
    add_run_dir(p)


def _announce_view(url: str) -> None:
    """Print the view's URL; open a browser only where there is a desktop to show it on."""
    print(f"live view: {url} (open it in a browser; it is up once the view node reports ready)", flush=True)
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        import webbrowser
        with contextlib.suppress(webbrowser.Error):
            webbrowser.open(url, new=2)


def _identity(path: Path) -> str:
    """The rendered session file's size and modification time (a file put in its place differs)."""
    st = path.stat()
    return f"{st.st_size} {st.st_mtime_ns}"


def run(args: argparse.Namespace) -> int:
    from streamer.commands import synth
    from streamer.config import load_pipeline
    from streamer.runtime import transport
    from streamer.runtime.launch import Launcher
    from streamer.runtime.plan import format_plan, validate

    model = Path(args.model) if args.model else default_model()
    if not model.is_file():
        raise ConfigError(f"model file {str(model)!r} not found",
                          "pass --model, or restore configs/model-default.npz (git checkout; its recipe: docs/frames.md, 'Default model')")
    base = Path(args.dir) if args.dir else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "streamer" / "demo"
    base.mkdir(parents=True, exist_ok=True)
    session = base / "session.mcap"
    stamp = base / "session.args"
    want = f"units={args.units} seed={args.seed}"
    made = stamp.read_text().splitlines() if stamp.is_file() else []
    if session.is_file() and not args.fresh and (not made or (made[1:] and made[1:] != [_identity(session)])):
        raise ConfigError(f"{session} was not rendered by streamer demo (or was replaced since): not overwriting it",
                          "pass another --dir, or --fresh to render over it")
    if args.fresh or not session.is_file() or made[:1] != [want]:
        print(f"rendering a synthetic session ({args.units} units, seed {args.seed}) into {session} ...", flush=True)
        sp = argparse.ArgumentParser(prog="streamer synth")
        synth.add_arguments(sp)
        rc = synth.run(sp.parse_args([str(session), "--units", str(args.units), "--seed", str(args.seed),
                                      "--streams", "synced", "--marker-layout", "compact", "--jpeg-quality", "85",
                                      "--overwrite"]))   # its own session: refused above when it is not
        if rc:
            return rc
        stamp.write_text(f"{want}\n{_identity(session)}")
    if args.view and not 1 <= args.view_port <= 65535:
        raise ConfigError(f"--view-port {args.view_port} is not a port", "use 1024..65535, e.g. 8765")
    if args.view:
        from streamer.view.web import bind
        try:
            bind("127.0.0.1", args.view_port).close()
        except ConfigError:
            raise ConfigError(f"--view-port {args.view_port} is taken (an earlier demo or another program)",
                              "stop it, or pass another --view-port") from None
    cfg = write_config(base / "demo.toml", "session.mcap", model, speed=args.speed, provisional=args.provisional,
                       view_port=args.view_port if args.view else None)
    plan = validate(load_pipeline(cfg), args.run_dir, kinds=KINDS)
    print(format_plan(plan), flush=True)
    if args.view:
        _announce_view(f"http://127.0.0.1:{args.view_port}/")
    transport.secure_run_dir(plan.run_dir)
    logging.getLogger("streamer.launch").setLevel(logging.INFO)
    print(f"starting {len(plan.nodes)} processes; each warms up before its producer starts (the first run "
          "compiles numba kernels: ~1-2 min; later runs start in seconds). Ctrl-C stops.", flush=True)
    rc = Launcher(plan, ready_timeout=READY_TIMEOUT_S).run(args.seconds)
    rd = f" --run-dir {args.run_dir}" if args.run_dir else ""
    print(f"\nrepeat live: streamer run {cfg}{rd}\nlabel offline: streamer label {session} --config {cfg}")
    return rc
