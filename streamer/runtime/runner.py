"""Run ONE node of a pipeline in this process (``python -m nodes CONFIG NODE_ID``: :mod:`.entry`).

Lifecycle (states published on ``<id>/heartbeat`` every ``heartbeat_s``, default 0.5 s, each
carrying the node's stats counters):

``starting``  socket bound, upstream heartbeats subscribed, ``node.open()`` running (warm-up);
``ready``     opened; now waiting (≤ ``ready_timeout_s``, default 10 s) until every in-pipeline
              consumer of our outputs has subscribed (its ready marker, :func:`.bindings.ready_topic`:
              a subscriber from outside never counts), so nothing is lost to slow joiners;
``running``   data topics subscribed (a stage) / ``produce()`` pulled (a source);
``done``      end of stream: a source's ``produce()`` is exhausted, or every upstream of a
              stage reported ``done``; ``flush()`` outputs are published, then ``done`` is repeated
              until the in-pipeline consumers have left (≤ ``drain_timeout_s``, default 30 s), and
              for other heartbeat subscribers ≤ ``done_linger_s`` (default 2 s);
``stopping``  SIGINT/SIGTERM (or ``stop_event``): ``flush()`` is published (≤ 2 s), then exit.

Exit codes: 0 done (or stopped via ``stop_event``), 1 crashed (unexpected exception, traceback
logged; ``produce()`` raising counts), 2 configuration/user error (a StreamerError from params,
sockets or ``open()``; one line), 128 + signal number when stopped by a signal (130 SIGINT,
143 SIGTERM). An exception from ``on_input``/``flush`` is counted (``error_on_input``/
``error_flush``), logged with its traceback at most once a second, and the node goes on.
"""
from __future__ import annotations

import logging
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

import zmq

from streamer.codec_gen import clamp_int64
from streamer.config import Pipeline
from streamer.errors import StreamerError
from streamer.messages import Heartbeat, Record
from streamer.runtime import settings, transport
from streamer.runtime.bindings import HEARTBEAT, READY_PREFIX
from streamer.runtime.inputs import InputSet
from streamer.runtime.node import Node, NodeContext, NodeKinds
from streamer.runtime.publisher import Publisher
from streamer.runtime.ratelog import RateLimitedLog
from streamer.runtime.wiring import open_publisher, wiring

EXIT_DONE, EXIT_CRASH, EXIT_CONFIG = 0, 1, 2


class NodeRunner:
    """Owns the sockets, heartbeats, signals and stats of one node (see module docstring)."""

    def __init__(self, pipeline: Pipeline, node_id: str, run_dir: Path | str, kinds: NodeKinds,
                 stop_event: threading.Event | None = None, node_class: type[Node] | None = None):
        self.pipeline, self.id, self.run_dir, self.kinds = pipeline, node_id, Path(run_dir), kinds
        self._hb_topic = f"{node_id}/{HEARTBEAT}"
        self.stop_event = stop_event
        self.node_class = node_class
        self.log = logging.getLogger(f"streamer.runner.{node_id}")
        self.rlog = RateLimitedLog(self.log)
        self.stats: Counter = Counter()
        self.state = "starting"
        self.signum = 0
        self.stop_count = 0
        self.stop_deadline = float("inf")
        self._next_hb = 0.0
        def s(k):
            return settings.get(pipeline, k)
        self.heartbeat_s, self.ready_timeout_s = s("heartbeat_s"), s("ready_timeout_s")
        self.done_linger_s, self.drain_timeout_s = s("done_linger_s"), s("drain_timeout_s")
        self.hwm, self.latest_hwm, self.fresh_hwm = s("hwm"), s("latest_hwm"), s("fresh_hwm")
        self.node: Node | None = None
        self.pub: Publisher | None = None
        self.inputs: InputSet | None = None

    # ---- control ---------------------------------------------------------------------------
    @property
    def stopping(self) -> bool:
        if self.stop_event is not None and self.stop_event.is_set() and not self.stop_count:
            self.stop_count, self.stop_deadline = 1, time.monotonic() + 2.0
        return self.stop_count > 0

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.signum = self.signum or signum
        self.stop_count += 1
        self.stop_deadline = min(self.stop_deadline, time.monotonic() + 2.0)

    def _abort_send(self) -> bool:
        return self.stopping and (self.stop_count > 1 or time.monotonic() > self.stop_deadline)

    def heartbeat(self, force: bool = False, lossless: bool = False) -> None:
        now = time.monotonic()
        if self.pub is None or (not force and now < self._next_hb):
            return
        self._next_hb = now + self.heartbeat_s
        self.pub.service()
        stats = {str(k): clamp_int64(v) for k, v in self.stats.items() if isinstance(v, (int, float))}
        hb = Heartbeat(stamp_ns=time.time_ns(), node=self.id, state=self.state, pid=os.getpid(), stats=stats)
        self.pub.send(self._hb_topic, hb, lossless=lossless, abort=self._abort_send)

    def _set_state(self, state: str) -> None:
        self.state = state
        self.heartbeat(force=True, lossless=state == "done")

    def publish(self, outs: Iterable[tuple[str, Record]] | None, where: str) -> None:
        """Publish a node's outputs; an exception while producing them is counted, not raised."""
        try:
            for name, rec in outs or ():
                spec = self.out_specs.get(name)
                if spec is None or type(rec) is not spec:
                    self.stats[f"error_output_{name}"] += 1
                    self.rlog.warning(f"out:{name}", "%s yielded %s on output %r (declared: %s)", where,
                                      type(rec).__name__, name, getattr(spec, "__name__", "none"))
                    continue
                self.pub.send(f"{self.id}/{name}", rec, idle=self.heartbeat, abort=self._abort_send)
        except Exception as e:
            self.stats[f"error_{where}"] += 1
            self.rlog.warning(f"err:{where}", "%s raised %s: %s", where, type(e).__name__, e, exc_info=True)

    # ---- main ------------------------------------------------------------------------------
    def run(self) -> int:
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(sig, self._on_signal)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})   # the launcher starts us with it blocked
        ctx = zmq.Context()
        auth = None
        code = EXIT_CRASH
        try:
            try:
                auth = self._setup(ctx)
            except StreamerError as e:
                self.log.error("cannot start node %r: %s", self.id, e)
                return (code := EXIT_CONFIG)
            code = self._lifecycle()
            return code
        except Exception:
            self.log.exception("node %r crashed", self.id)
            return (code := EXIT_CRASH)
        finally:
            if self.node is not None:
                try:
                    self.node.close()
                except Exception:
                    self.log.exception("close() raised")
            if self.inputs is not None:
                self.inputs.close()
            if self.pub is not None:
                self.pub.close(200)
            if auth is not None:
                auth.stop()
            ctx.term()
            for sig, h in handlers.items():
                signal.signal(sig, h)
            self.log.info("exit %d; stats %s", code, dict(sorted(self.stats.items())))

    def _setup(self, ctx: zmq.Context) -> transport.Authenticator | None:
        p = self.pipeline
        cfg = p.node(self.id)
        cls = self.node_class or self.kinds.resolve(cfg.kind)
        nctx = NodeContext(node_id=self.id, config_dir=p.config_dir, run_dir=self.run_dir,
                           log=logging.getLogger(f"streamer.node.{self.id}"), stats=self.stats,
                           pipeline_text=p.text)
        self.node = cls(self.id, cfg.params, nctx)
        w = wiring(p, self.id, cls, self.node.p, self.run_dir, self.kinds)
        self.out_specs = w.outputs
        curve = transport.security_settings(p) if w.needs_curve else None
        self.pub, auth = open_publisher(ctx, self.id, w, self.run_dir, curve, hwm=self.hwm, latest_hwm=self.latest_hwm,
                                        fresh_hwm=self.fresh_hwm, stats=self.stats, log=self.log)
        self.expected = w.expected
        self.lossless_topics = w.lossless_topics
        self._set_state("starting")
        if w.bindings:
            self.inputs = InputSet(ctx, w.bindings, w.upstream_endpoints, stats=self.stats, log=self.log,
                                   hwm_all=self.hwm, hwm_latest=self.latest_hwm, curve=curve,
                                   secure=w.upstream_secure, consumer=self.id, hwm_fresh=self.fresh_hwm)
        self.node.open()
        return auth

    def _lifecycle(self) -> int:
        self._set_state("ready")
        if self.expected:
            short = self.pub.wait_for(self.expected, self.ready_timeout_s, idle=self.heartbeat,
                                      abort=lambda: self.stopping)
            if short and not self.stopping:
                self.log.warning("consumers %s have not subscribed after %.0f s; starting anyway "
                                 "(they will miss the first messages)", _who(short), self.ready_timeout_s)
        if self.inputs is not None:
            self.inputs.subscribe_data()
        if not self.stopping:
            self._set_state("running")
        eos = self._run_source() if self.inputs is None else self._run_stage()
        if eos is None:  # produce() crashed
            return EXIT_CRASH
        if self.inputs is not None:
            self.inputs.close()
            self.inputs = None
        self.publish(self.node.flush(), "flush")
        if eos and not self.stopping:
            self._set_state("done")
            self._linger()
            return EXIT_DONE
        self._set_state("stopping")
        return 128 + self.signum if self.signum else EXIT_DONE

    def _run_source(self) -> bool | None:
        it = self.node.produce()
        if it is None:
            self.log.warning("source node %r produced nothing (produce() returned None)", self.id)
            return True
        it = iter(it)
        while not self.stopping:
            self.heartbeat()  # also reads pending subscriptions
            try:
                item = next(it)
            except StopIteration:
                return True
            except StreamerError as e:  # e.g. a camera that went away: one line, exit 1 (restartable)
                self.log.error("source %r failed: %s", self.id, e)
                return None
            except Exception:
                self.log.exception("produce() of %r raised", self.id)
                return None
            if item is not None:  # None: nothing yet (a camera waiting, reconnecting); heartbeats go on
                self.publish((item,), "produce")
        return False

    def _run_stage(self) -> bool:
        node, inputs = self.node, self.inputs
        while not self.stopping:
            self.heartbeat()  # also reads pending subscriptions
            timeout = min(100.0, max(1.0, (self._next_hb - time.monotonic()) * 1000))
            deliveries = inputs.poll(int(timeout))
            for name in inputs.take_restarts():
                try:
                    node.on_upstream_restart(name)
                except Exception as e:
                    self.stats["error_on_upstream_restart"] += 1
                    self.rlog.warning("err:restart", "on_upstream_restart raised %s", e, exc_info=True)
            for b, _header, rec in deliveries:
                try:
                    outs = node.on_input(b.name, rec)
                except Exception as e:
                    self.stats["error_on_input"] += 1
                    self.rlog.warning("err:on_input", "on_input raised %s: %s", type(e).__name__, e, exc_info=True)
                    continue
                self.publish(outs, "on_input")
                self.heartbeat()
            if inputs.all_done():
                return True
        return False

    def _linger(self) -> None:
        """Repeat ``done`` until our in-pipeline consumers have left (they leave after seeing it;
        a ``latest`` one may have lost its copies of our heartbeat while it was slow or frozen)
        for ≤ ``drain_timeout_s``, anyone else watching our heartbeats for ≤ ``done_linger_s``."""
        hb = self._hb_topic
        t0 = time.monotonic()
        last_log = t0
        while not self.stopping:
            self.pub.service()
            now = time.monotonic()
            busy = [m for m in self.expected if self.pub.subscribers(m)]
            if not busy and (self.pub.subscribers(hb) == 0 or now - t0 >= self.done_linger_s):
                return
            if busy and now - t0 >= self.drain_timeout_s:
                self.log.warning("consumers %s still connected after %.0f s; exiting", _who(busy), now - t0)
                return
            if busy and now - last_log >= 5.0:
                last_log = now
                self.log.info("waiting for consumers %s to finish", _who(busy))
            self.heartbeat(force=now - t0 < 1.0 or not busy)
            time.sleep(0.05)


def _who(markers) -> str:
    """"pose (camera/frames), …" from ready markers (:func:`.bindings.ready_topic`)."""
    return ", ".join(m.lstrip(READY_PREFIX).replace(READY_PREFIX, " (", 1) + ")" for m in markers)


def run_node(pipeline: Pipeline, node_id: str, run_dir: Path | str | None = None,
             stop_event: threading.Event | None = None, *, kinds: NodeKinds,
             node_class: type[Node] | None = None) -> int:
    """Run node ``node_id`` of ``pipeline`` until done or stopped; returns the exit code.

    ``kinds`` resolves node kinds (this node's and its consumers', for their input policies);
    ``run_dir`` defaults to :func:`.transport.default_run_dir`. ``node_class`` overrides this
    node's kind lookup (tests). ``stop_event`` (set from another thread) requests a graceful stop.
    """
    log = logging.getLogger(f"streamer.runner.{node_id}")
    try:
        if run_dir is None:
            run_dir = transport.default_run_dir(pipeline)
        runner = NodeRunner(pipeline, node_id, run_dir, kinds, stop_event, node_class)
    except StreamerError as e:  # a setting `streamer plan` refuses: one line, never retried
        log.error("cannot start node %r: %s", node_id, e)
        return EXIT_CONFIG
    return runner.run()
