"""The live view in a real browser: headless Chromium (Debian's ``chromium``) driven by Playwright
against a replayed session (joints, segments and labels a pipeline produced, ~70 s at 30 fps,
replayed in real time by ``streamer run`` into a view node).

Checked: the label text and every final label match the pipeline's; the canvases show the
skeleton where the data puts it (pixel colours on the bones, nothing in the corners, distances
in the two pictures equal the recorded joints'); the page keeps up for a minute at 30 fps
(frames drawn / frames published, how far behind the newest frame the page is) without its JS
heap or DOM growing; the view's own latency, record publish → drawn, is measured from the
replayer's publish time (header ``sent_ns``, seen by a subscriber in this test) to the page's
clock when it drew that frame (same machine, same clock), and printed (``pytest -s``).
Without Chromium or Playwright every test skips with the reason.
"""
from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest
from _viewkit import Live, browser_missing

pytestmark = pytest.mark.slow
KEEP_UP_S = 60.0
FPS = 30.0
COLORS = {"torso": (226, 232, 240), "left": (96, 165, 250), "right": (251, 146, 60)}


if browser_missing():
    if os.environ.get("STREAMER_REQUIRE_BROWSER"):    # CI installs the browser: its absence is a failure
        pytest.fail(f"STREAMER_REQUIRE_BROWSER is set but {browser_missing()}", pytrace=False)
    pytest.skip(browser_missing(), allow_module_level=True)


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    lv = Live(tmp_path_factory.mktemp("viewb"))
    try:
        lv.start()
        yield lv
    finally:
        lv.close()


def test_label_text_appears_and_matches_the_pipelines_labels(live):
    live.wait("streamerView.finals.length >= 2")
    text = live.page.inner_text("#label")
    latest = live.js("streamerView.latest.label.label")
    classes = live.js("streamerView.latest.label.classes")
    assert text == latest and text in classes
    finals = [tuple(f) for f in live.js("streamerView.finals.map(f => [f.i, f.label])")]
    assert finals == live.info["finals"][:len(finals)]
    assert live.page.inner_text("#nodes") .count("pose") == 1 and not live.errors


def test_canvas_shows_the_skeleton_where_the_data_puts_it(live):
    live.wait("streamerView.lastDrawn !== null")
    got = live.js("""(() => {
      const S = streamerView, d = S.lastDrawn, names = S.skeleton.joints, out = {stamp: d.stamp, views: {}};
      for (const id of ["front", "side"]) {
        const c = document.getElementById(id), g = c.getContext("2d"), T = S.transform[id];
        const px = (p) => [T.ox + (p[0] - T.u0) * T.s, T.oy + (T.v1 - p[1]) * T.s];
        const pix = (x, y) => Array.from(g.getImageData(Math.round(x), Math.round(y), 1, 1).data);
        const pts = d[id], bones = {};
        for (const [a, b] of S.skeleton.bones) {
          if (!d.ok[a] || !d.ok[b]) continue;
          const p = px(pts[a]), q = px(pts[b]);
          bones[names[a] + "-" + names[b]] = pix((p[0] + q[0]) / 2, (p[1] + q[1]) / 2);
        }
        const all = g.getImageData(0, 0, c.width, c.height).data;
        let inked = 0;
        for (let k = 3; k < all.length; k += 4) if (all[k] > 0) inked++;
        out.views[id] = {bones, corners: [pix(1, 1), pix(c.width - 2, 1)], inked, area: c.width * c.height, pts};
      }
      return out;
    })()""")
    for name, view in got["views"].items():
        assert all(c[3] == 0 for c in view["corners"])               # nothing drawn away from the figure
        assert 300 < view["inked"] < 0.25 * view["area"]
        hits = {}
        for bone, rgba in view["bones"].items():
            side = bone.split("-")[1][:2]
            want = [COLORS["left" if side == "l_" else "right" if side == "r_" else "torso"]]
            if name == "side":                     # seen from the side, left and right limbs cover each other
                want = list(COLORS.values())
            hits[bone] = rgba[3] == 255 and min(max(abs(int(a) - b) for a, b in zip(rgba, w)) for w in want) <= 40
        assert sum(hits.values()) >= 0.8 * len(hits) >= 0.8 * 15, (name, hits, view["bones"])
    # the pictures are the recorded joints seen from two sides: heights and horizontal distances agree
    k = live.stamps[got["stamp"]]
    j = live.info["joints"][k].astype(np.float64)
    f = np.array(got["views"]["front"]["pts"], float)
    s = np.array(got["views"]["side"]["pts"], float)
    np.testing.assert_allclose(f[:, 1], j[:, 2], atol=2e-4)
    dxy = np.linalg.norm(j[:, None, :2] - j[None, :, :2], axis=2)
    dpic = np.hypot(f[:, None, 0] - f[None, :, 0], s[:, None, 0] - s[None, :, 0])
    np.testing.assert_allclose(dpic, dxy, atol=5e-4)


def test_page_keeps_up_at_30_fps_for_a_minute_without_growing(live):
    live.js("streamerView.takeDrawLog()")
    heap0, dom0 = live.heap()
    drawn: list[list] = []
    lags: list[float] = []
    t0 = time.monotonic()
    pub0 = len(live.sent)
    while time.monotonic() - t0 < KEEP_UP_S:
        time.sleep(1.0)
        newest = max(live.sent.values(), default=0)
        shown = live.js("streamerView.lastDrawn && streamerView.lastDrawn.stamp")
        if shown in live.sent and newest:
            lags.append((newest - live.sent[shown]) / 1e6)       # ms the page is behind the newest frame
        drawn += live.js("streamerView.takeDrawLog()")
    published = len(live.sent) - pub0
    heap1, dom1 = live.heap()
    stamps = {d[0] for d in drawn}
    lat = np.array([d[3] - live.sent[d[0]] / 1e6 for d in drawn if d[0] in live.sent])      # publish -> drawn
    own = np.array([d[3] - d[1] for d in drawn])                                            # view got it -> drawn
    result = {"published": published, "drawn_frames": len(stamps), "drawn_ratio": round(len(stamps) / published, 3),
              "publish_to_drawn_ms": {"p50": round(float(np.median(lat)), 1),
                                      "p95": round(float(np.percentile(lat, 95)), 1),
                                      "max": round(float(lat.max()), 1)},
              "view_received_to_drawn_ms_p50": round(float(np.median(own)), 1),
              "behind_newest_ms": {"p50": round(float(np.median(lags)), 1), "max": round(float(max(lags)), 1)},
              "js_heap_kb": [heap0 // 1024, heap1 // 1024], "dom_nodes": [dom0, dom1]}
    print("\nview keep-up:", json.dumps(result))
    assert published >= 0.9 * FPS * KEEP_UP_S                     # the replay really ran at 30 fps
    assert len(stamps) >= 0.8 * published, result                  # the page drew (nearly) every frame
    assert np.median(lags) < 250 and np.median(lat) < 250, result  # and stayed with the newest one
    assert heap1 - heap0 < max(1 << 20, heap0 // 4), result        # no growth beyond noise (after GC)
    # no DOM growth: a leak of one node per drawn frame adds ~1,800; text nodes replaced by each
    # update come and go (±40 seen under load, before the collector has run)
    assert dom1 - dom0 <= 100, result
    assert not live.errors


def test_every_final_label_reaches_the_page_and_the_end_is_shown(live):
    live.wait("streamerView.ended", timeout_s=60)
    finals = [tuple(f) for f in live.js("streamerView.finals.map(f => [f.i, f.label])")]
    assert finals == live.info["finals"] and len(finals) >= 30
    assert "stream ended" in live.page.inner_text("#banner")
    assert live.proc.wait(30) == 0, "".join(live.out)[-3000:]
