// streamer live view: draws the newest state it has, once per animation frame, and acknowledges
// each drawn state so the server never sends faster than this page draws (keep-latest).
// Protocol: streamer/view/server.py. No libraries, no network access but this page's server.
"use strict";
(() => {
  const TIMELINE_S = 20;          // seconds of timeline shown
  const FINAL_LOG = 500;          // final labels kept for inspection (window.streamerView.finals)
  const DRAW_LOG = 4096;          // ring of drawn frames: stamp and time drawn (latency measurements)
  const COLORS = { torso: "#e2e8f0", left: "#60a5fa", right: "#fb923c", floor: "#334155" };
  const PALETTE = ["#38bdf8", "#a78bfa", "#f472b6", "#34d399", "#fbbf24", "#f87171", "#2dd4bf", "#c084fc",
                   "#fb7185", "#a3e635", "#60a5fa", "#facc15", "#4ade80", "#e879f9", "#fdba74", "#93c5fd"];
  const CLASS_COLORS = ["#f472b6", "#a78bfa", "#fbbf24", "#34d399", "#38bdf8", "#fb7185", "#a3e635", "#fdba74",
                        "#2dd4bf", "#c084fc", "#facc15", "#93c5fd"];  // by class index: neighbours differ
  const $ = (id) => document.getElementById(id);

  const S = {                      // everything the page knows; exposed for tests and the curious
    skeleton: null, latest: null, drawnSeq: 0, drawn: 0, received: 0, skipped: 0,
    labels: [], behs: [], segs: new Map(), finals: [], behFinals: [], transform: {}, lastDrawn: null,
    drawLog: { stamp: new Array(DRAW_LOG), drawn: new Float64Array(DRAW_LOG), arrived: new Float64Array(DRAW_LOG),
               recv: new Float64Array(DRAW_LOG), n: 0 },
    viewLat: new Float64Array(31), viewLatN: 0, rate: { t0: performance.now(), n: 0 }, ended: false,
  };
  window.streamerView = S;
  // [[stamp, view received ms, page received ms, drawn ms], ...] of the frames drawn since the last call
  S.takeDrawLog = () => {
    const L = S.drawLog, n = Math.min(L.n, DRAW_LOG), out = [];
    for (let k = L.n - n; k < L.n; k++) {
      const i = k % DRAW_LOG;
      out.push([L.stamp[i], L.recv[i], L.arrived[i], L.drawn[i]]);
    }
    L.n = 0;
    return out;
  };

  let ws = null, retry = 500, rafPending = false, images = [];
  const nowMs = () => performance.timeOrigin + performance.now();

  function connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(`${proto}//${location.host}/ws${location.search}`);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { retry = 500; setConn("live", "ok"); };
    ws.onclose = () => {
      setConn(S.ended ? "closed" : "disconnected — reconnecting", S.ended ? "" : "bad");
      setTimeout(connect, retry);
      retry = Math.min(5000, retry * 2);
    };
    ws.onmessage = (ev) => {
      if (typeof ev.data !== "string") { onImage(ev.data); return; }
      const m = JSON.parse(ev.data);
      if (m.t === "state") {
        if (S.latest && S.latest.seq !== S.drawnSeq) S.skipped++;   // superseded before it was drawn
        m.arrived_ms = nowMs(); S.latest = m; S.received++;
        schedule();
      } else if (m.t === "events") {
        applyEvents(m.events); schedule();
      } else if (m.t === "hello") {
        S.skeleton = m.skeleton; S.labels = []; S.behs = []; S.segs.clear(); lastFinal = { label: null, beh: null };
        applyEvents(m.events);
        if (m.ended) onEnd();
        schedule();
      } else if (m.t === "end") {
        onEnd();
      }
    };
  }

  function setConn(text, cls) { const c = $("conn"); c.textContent = text; c.className = "badge " + cls; }
  function onEnd() {
    S.ended = true;
    const b = $("banner"); b.hidden = false; b.textContent = "stream ended — showing the last picture";
  }
  function schedule() { if (!rafPending) { rafPending = true; requestAnimationFrame(draw); } }

  // the last final event of each kind: a final with its i and t0 again is its revision (its end)
  let lastFinal = { label: null, beh: null };
  function addFinal(kind, e, timeline, log, entry) {
    const o = lastFinal[kind];
    if (o && o.e.i === e.i && o.e.t0 === e.t0) { o.e.t1 = e.t1; o.f.t1 = e.t1; return; }
    timeline.push(e);
    log.push(entry);
    if (log.length > FINAL_LOG) log.splice(0, log.length - FINAL_LOG);
    lastFinal[kind] = { e, f: entry };
  }

  function applyEvents(evs) {
    for (const e of evs) {
      if (e.k === "reset") { S.labels = []; S.behs = []; S.segs.clear(); lastFinal = { label: null, beh: null }; continue; }
      if (e.k === "label") {
        addFinal("label", e, S.labels, S.finals, { i: e.i, label: e.label, t0: e.t0, t1: e.t1, p: e.p });
      } else if (e.k === "beh") {
        addFinal("beh", e, S.behs, S.behFinals, { i: e.i, name: e.name, t0: e.t0, t1: e.t1, p: e.p });
      } else if (e.k === "seg") {
        S.segs.set(e.limb + ":" + e.i, e);
      }
    }
  }

  // ---- drawing ------------------------------------------------------------------------------
  function draw() {
    rafPending = false;
    const st = S.latest;
    if (!st || st.seq === S.drawnSeq) { drawTimeline(); return; }
    if (st.skeleton && S.skeleton) {
      drawFigure("front", st.skeleton.front, st.skeleton);
      drawFigure("side", st.skeleton.side, st.skeleton);
      S.lastDrawn = { stamp: st.skeleton.stamp, front: st.skeleton.front, side: st.skeleton.side,
                      ok: st.skeleton.ok, seq: st.seq };
    }
    drawLabel(st.label);
    drawBehaviour(st.behaviour);
    drawNodes(st.nodes);
    drawTimeline();
    $("mode").textContent = "replayed session"; $("mode").hidden = !st.replay;
    const t = nowMs();
    S.drawnSeq = st.seq; S.drawn++; S.rate.n++;
    if (st.skeleton) {
      const L = S.drawLog;
      L.stamp[L.n % DRAW_LOG] = st.skeleton.stamp; L.drawn[L.n % DRAW_LOG] = t;
      L.arrived[L.n % DRAW_LOG] = st.arrived_ms; L.recv[L.n % DRAW_LOG] = st.skeleton.recv_ms; L.n++;
      S.viewLat[S.viewLatN++ % S.viewLat.length] = t - st.skeleton.recv_ms;
      drawLatency(st.skeleton);
    }
    if (ws && ws.readyState === WebSocket.OPEN) {
      ws.send(JSON.stringify({ t: "ack", seq: st.seq, drawn_ms: t, recv_ms: st.skeleton ? st.skeleton.recv_ms : t }));
    }
  }

  function fit(canvas, box) {       // world box (u0, u1, v0, v1) metres -> pixels, equal aspect
    const pad = 12, w = canvas.width - 2 * pad, h = canvas.height - 2 * pad;
    const s = Math.min(w / (box[1] - box[0]), h / (box[3] - box[2]));
    const ox = pad + (w - s * (box[1] - box[0])) / 2, oy = pad + (h - s * (box[3] - box[2])) / 2;
    return { s, ox, oy, u0: box[0], v1: box[3] };
  }
  const px = (T, p) => [T.ox + (p[0] - T.u0) * T.s, T.oy + (T.v1 - p[1]) * T.s];

  function drawFigure(id, pts, sk) {
    const c = $(id), g = c.getContext("2d"), T = fit(c, sk.box);
    S.transform[id] = T;
    g.clearRect(0, 0, c.width, c.height);
    g.strokeStyle = COLORS.floor; g.lineWidth = 1;
    const f0 = px(T, [sk.box[0], 0]), f1 = px(T, [sk.box[1], 0]);
    g.beginPath(); g.moveTo(f0[0], f0[1]); g.lineTo(f1[0], f1[1]); g.stroke();
    const names = S.skeleton.joints, ok = sk.ok;
    const side = (j) => names[j].startsWith("l_") ? COLORS.left : names[j].startsWith("r_") ? COLORS.right : COLORS.torso;
    g.lineWidth = 5; g.lineCap = "round";
    for (const [a, b] of S.skeleton.bones) {
      if (!ok[a] || !ok[b] || pts[a][0] === null || pts[b][0] === null) continue;
      const p = px(T, pts[a]), q = px(T, pts[b]);
      g.strokeStyle = side(b);
      g.beginPath(); g.moveTo(p[0], p[1]); g.lineTo(q[0], q[1]); g.stroke();
    }
    for (let j = 0; j < pts.length; j++) {
      if (!ok[j] || pts[j][0] === null) continue;
      const p = px(T, pts[j]);
      g.fillStyle = side(j);
      g.beginPath(); g.arc(p[0], p[1], names[j] === "head" ? 9 : 4, 0, 2 * Math.PI);
      if (sk.flags[j] >= 2) { g.lineWidth = 2; g.strokeStyle = side(j); g.stroke(); g.lineWidth = 5; } else g.fill();
    }
  }

  let barClasses = "";
  function drawLabel(lab) {
    if (!lab) return;
    const el = $("label");
    el.textContent = lab.label; el.className = lab.final ? "final" : "provisional";
    $("labelinfo").textContent = `unit ${lab.unit} · ${lab.final ? "final" : "provisional"} · ` +
      `${lab.t0.toFixed(1)}–${lab.t1.toFixed(1)} s`;
    const key = lab.classes.join(",");
    const bars = $("bars");
    if (key !== barClasses) {
      barClasses = key; bars.textContent = "";
      for (const name of lab.classes) {
        const row = document.createElement("div"); row.className = "bar";
        row.innerHTML = '<span></span><div class="track"><div class="fill"></div></div><span></span>';
        row.children[0].textContent = name; row.children[0].title = name; bars.appendChild(row);
      }
    }
    let best = -1, bi = -1;
    lab.p.forEach((p, i) => { if (p !== null && p > best) { best = p; bi = i; } });
    lab.p.forEach((p, i) => {
      const row = bars.children[i], v = p === null ? 0 : p;
      row.className = i === bi ? "bar top" : "bar";
      row.children[1].firstChild.style.width = (100 * v).toFixed(1) + "%";
      row.children[2].textContent = v.toFixed(2);
    });
  }

  function drawBehaviour(b) {
    const el = $("behaviour");
    if (!b) { el.textContent = ""; return; }
    el.textContent = `behaviour: ${b.name} · ${b.final ? "done" : `${b.matched}/${b.length} units`} · p ${b.p === null ? "–" : b.p.toFixed(2)}`;
    el.className = b.final ? "final" : "dim";
  }

  function drawLatency(sk) {
    $("lat_pipe").textContent = sk.lat_ms === null ? "n/a (replayed stamps)" : sk.lat_ms.toFixed(1) + " ms";
    const n = Math.min(S.viewLatN, S.viewLat.length), a = Array.from(S.viewLat.slice(0, n)).sort((x, y) => x - y);
    $("lat_view").textContent = n ? a[n >> 1].toFixed(1) + " ms" : "–";
    const dt = (performance.now() - S.rate.t0) / 1000;
    if (dt >= 1) { $("fps").textContent = (S.rate.n / dt).toFixed(1); S.rate = { t0: performance.now(), n: 0 }; }
    $("skipped").textContent = String(S.skipped);
    $("frame").textContent = `${sk.fi} (t = ${sk.ts.toFixed(2)} s)`;
  }

  const nodeRows = new Map();
  function drawNodes(nodes) {
    const body = $("nodes").tBodies[0];
    for (const [id, n] of Object.entries(nodes || {})) {
      let row = nodeRows.get(id);
      if (!row) {
        row = body.insertRow(); for (let k = 0; k < 5; k++) row.insertCell();
        row.cells[0].textContent = id; nodeRows.set(id, row);
      }
      const state = n.silent ? `silent ${n.age_s.toFixed(0)} s` : n.state;
      row.cells[1].textContent = state;
      row.cells[1].className = "st-" + (n.silent ? "silent" : n.age_s === null ? "unseen" : n.state);
      row.cells[2].textContent = n.dropped; row.cells[3].textContent = n.errors; row.cells[4].textContent = n.restarts;
    }
  }

  const colorOf = (s) => { let h = 0; for (const ch of String(s)) h = (h * 31 + ch.charCodeAt(0)) >>> 0; return PALETTE[h % PALETTE.length]; };
  function drawTimeline() {
    const c = $("timeline"), g = c.getContext("2d");
    const st = S.latest, now = st && st.skeleton ? st.skeleton.ts : (st && st.label ? st.label.t1 : 0);
    const t0 = now - TIMELINE_S, left = 90, w = c.width - left - 8, rowH = 24;
    const x = (t) => left + (t - t0) / TIMELINE_S * w;
    g.clearRect(0, 0, c.width, c.height);
    const top = S.behs.length || (st && st.behaviour) ? 1 : 0;          // a behaviours row once there are any
    const rows = (top ? ["behaviours"] : []).concat(["actions"], S.skeleton ? S.skeleton.limbs : []);
    const need = 30 + rows.length * rowH;
    if (c.height !== need) c.height = need;
    g.font = "12px system-ui, sans-serif"; g.textBaseline = "middle";
    rows.forEach((r, i) => { g.fillStyle = "#94a3b8"; g.fillText(r.replace("_", " "), 6, 10 + i * rowH + rowH / 2); });
    const bar = (row, a, b, color, text, alpha) => {
      const x0 = Math.max(left, x(a)), x1 = Math.min(left + w, x(b)), y = 12 + row * rowH;
      if (x1 <= x0) return;
      g.globalAlpha = alpha; g.fillStyle = color; g.fillRect(x0, y, x1 - x0 - 1, rowH - 4);
      g.globalAlpha = 1;
      if (text && x1 - x0 > 14) {        // the text, cut to the bar
        g.save(); g.beginPath(); g.rect(x0, y, x1 - x0 - 2, rowH - 4); g.clip();
        g.fillStyle = "#0f172a"; g.fillText(text, x0 + 3, y - 2 + rowH / 2); g.restore();
      }
    };
    S.labels = S.labels.filter((e) => e.t1 >= t0 - TIMELINE_S);      // bounded: only what can be shown
    S.behs = S.behs.filter((e) => e.t1 >= t0 - TIMELINE_S);
    for (const e of S.behs) bar(0, e.t0, e.t1, colorOf(e.name), e.name, 0.85);
    const classes = st && st.label ? st.label.classes : [];
    for (const e of S.labels) {
      const ci = classes.indexOf(e.label);
      bar(top, e.t0, e.t1, ci >= 0 ? CLASS_COLORS[ci % CLASS_COLORS.length] : colorOf(e.label), e.label, 1);
    }
    for (const [k, e] of S.segs) {
      if (e.t1 < t0 - TIMELINE_S) { S.segs.delete(k); continue; }
      bar(top + 1 + e.limb, e.t0, e.t1, e.prim < 0 ? "#475569" : PALETTE[e.prim % PALETTE.length], String(e.prim), e.prov ? 0.45 : 1);
    }
    g.strokeStyle = "#334155"; g.fillStyle = "#64748b";
    for (let t = Math.ceil(t0); t <= now; t += 1) {
      if (t < 0 || t % 5) continue;
      g.beginPath(); g.moveTo(x(t), 10); g.lineTo(x(t), 12 + rows.length * rowH); g.stroke();
      g.fillText(t + " s", Math.min(x(t) + 2, c.width - 30), 12 + rows.length * rowH + 8);
    }
  }

  // ---- camera images: one in flight, object URLs revoked (no memory growth) -----------------
  function onImage(buf) {
    const dv = new DataView(buf), n = dv.getUint32(0), head = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
    const box = $("camimgs"); $("cams").hidden = false;
    let off = 4 + n, pending = head.cams.length;
    const done = () => { if (--pending === 0 && ws && ws.readyState === WebSocket.OPEN) ws.send('{"t":"image_ack"}'); };
    head.cams.forEach((cam, i) => {
      if (!images[i]) { images[i] = document.createElement("img"); box.appendChild(images[i]); }
      const img = images[i], url = URL.createObjectURL(new Blob([new Uint8Array(buf, off, cam.bytes)], { type: cam.mime }));
      off += cam.bytes;
      const old = img.dataset.url;
      img.onload = img.onerror = () => { if (old) URL.revokeObjectURL(old); done(); };
      img.dataset.url = url; img.alt = cam.name; img.src = url;
    });
  }

  connect();
})();
