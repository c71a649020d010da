"""The live view shows the behaviour level: the behaviour under way in the label panel, final
behaviour units on a timeline row of their own — checked on the page payloads and in a real
browser (headless Chromium via Playwright; skipped without them, as tests/test_view_browser.py)."""
from __future__ import annotations

import time

import numpy as np
import pytest
from _viewkit import CHROMIUM, CHROMIUM_ARGS, browser_missing

from nodes.view import View
from streamer.messages import ActionLabel, BehaviourLabel
from streamer.runtime.node import NodeContext
from streamer.view.state import ViewState

T0 = 1_700_000_000_000_000_000
CLASSES = ("kick", "punch", "uppercut")


def act(i: int, label: str, final: bool = True) -> ActionLabel:
    s, e = T0 + i * 10**9, T0 + i * 10**9 + 8 * 10**8
    post = np.array([float(c == label) for c in CLASSES])
    return ActionLabel(stamp_ns=e, unit_index=i, start_frame=i * 30, end_frame=i * 30 + 24, start_ns=s, end_ns=e,
                       label=label, final=final, classes=CLASSES, posterior=post, log_likelihood=np.zeros(3))


def beh(occ: int, first: int, last: int, final: bool, matched: int = 3) -> BehaviourLabel:
    return BehaviourLabel(stamp_ns=T0 + last * 10**9 + 8 * 10**8, occurrence=occ, name="combo", final=final,
                          probability=0.9, matched=matched, length=3, start_frame=first * 30, end_frame=last * 30 + 24,
                          start_ns=T0 + first * 10**9, end_ns=T0 + last * 10**9 + 8 * 10**8,
                          units=("punch", "uppercut", "kick")[:matched], behaviours=("combo",),
                          unit_indices=np.arange(first, first + matched), posterior=np.array([0.9]))


def test_state_and_events_carry_the_behaviour():
    st = ViewState()
    st.update_label(act(0, "punch"), T0)
    assert st.update_behaviour(beh(0, 0, 1, False, matched=2), T0) == []       # provisional: state only
    assert st.state(T0)["behaviour"]["matched"] == 2 and not st.state(T0)["behaviour"]["final"]
    (ev,) = st.update_behaviour(beh(0, 0, 2, True), T0)
    # times from the first stamp seen (the first label's, 0.8 s after its unit began)
    assert ev == {"k": "beh", "i": 0, "t0": -0.8, "t1": 2.0, "name": "combo", "p": 0.9}


def _wait(page, expr: str, timeout_s: float = 15.0):
    """Poll ``expr`` in the page (its content policy forbids wait_for_function's eval)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if page.evaluate(expr):
            return
        time.sleep(0.05)
    raise AssertionError(f"page never satisfied {expr!r}")


@pytest.mark.skipif(browser_missing() is not None, reason=str(browser_missing()))
def test_the_page_shows_behaviours(tmp_path):
    from playwright.sync_api import sync_playwright
    node = View("view", {"port": 0}, NodeContext.for_tests("view", tmp_path))
    node.open()
    pw = sync_playwright().start()
    try:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1200, "height": 760})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto((tmp_path / "view.url").read_text().strip())
        _wait(page, "window.streamerView && window.streamerView.skeleton !== null")
        height0 = page.evaluate("document.getElementById('timeline').height")
        for i, lab in enumerate(["punch", "uppercut"]):
            node.on_input("labels", act(i, lab))
        node.on_input("behaviours", beh(0, 0, 1, False, matched=2))
        _wait(page, "document.getElementById('behaviour').textContent.includes('2/3')")
        node.on_input("labels", act(2, "kick"))
        node.on_input("behaviours", beh(0, 0, 2, True))
        _wait(page, "window.streamerView.behFinals.length === 1")
        time.sleep(0.3)                                          # a few frames drawn
        got = page.evaluate("[streamerView.behFinals[0], document.getElementById('behaviour').textContent, "
                            "document.getElementById('timeline').height]")
        assert got[0]["name"] == "combo" and (got[0]["t0"], got[0]["t1"]) == (-0.8, 2.0)
        assert "combo" in got[1] and "done" in got[1]
        assert got[2] == height0 + 24                             # one more timeline row
        # the behaviours row (the top one) is painted over the occurrence's span, the row below too
        ink = page.evaluate("""(() => { const c = document.getElementById('timeline'), g = c.getContext('2d');
            const px = (x, y) => Array.from(g.getImageData(x, y, 1, 1).data);
            return [px(c.width - 20, 12 + 12), px(c.width - 20, 12 + 24 + 12)]; })()""")
        assert all(p[3] > 0 and sum(p[:3]) > 150 for p in ink), ink
        assert not errors, errors
        browser.close()
    finally:
        pw.stop()
        node.close()
