// cableref live view: the state from server-sent events, drawn as text, a table and SVG plots.
// Served by the package itself (no CDN); no framework.
"use strict";
(function () {
  const token = new URLSearchParams(location.search).get("token");
  const q = token ? "?token=" + encodeURIComponent(token) : "";
  const $ = (id) => document.getElementById(id);
  const COLOURS = ["#1f77b4", "#d62728", "#2ca02c"];
  const SVGNS = "http://www.w3.org/2000/svg";
  let last = null;


  function fmt(v, nd) { return (v >= 0 ? "+" : "") + Number(v).toFixed(nd); }

  function el(name, attrs, parent, text) {
    const e = document.createElementNS(SVGNS, name);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }

  // Symmetric log scale, linear within the threshold (like the report's Fig. 8).
  function symlog(v, thr) { return Math.sign(v) * Math.log10(1 + Math.abs(v) / thr); }

  // A plot without data says what is coming instead of a blank panel.
  function waiting(svg, title, why) {
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    el("text", { x: 52, y: 12 }, svg, title);
    el("rect", { x: 52, y: 18, width: 446, height: 148, fill: "#f9fafb", stroke: "#d1d5db",
      "stroke-dasharray": "4 3" }, svg);
    el("text", { x: 275, y: 96, "text-anchor": "middle", class: "wait" }, svg, why);
    svg.setAttribute("data-n", 0);
    svg.setAttribute("data-waiting", "1");
  }

  // Tick labels of the value axis, at least MIN_GAP px apart: the thresholds first (the band
  // that matters), then the decades outwards, then 0 where there is room (the zero line shows it).
  const MIN_GAP = 14;
  function yticks(thr, ylim, y) {
    const wanted = [];
    for (let k = 0; k <= 4; k++) {
      for (const s of [1, -1]) {
        const v = s * thr * Math.pow(10, k);
        if (Math.abs(symlog(v, thr)) <= ylim) wanted.push(v);
      }
    }
    wanted.push(0);
    const placed = [];
    for (const v of wanted) {
      if (placed.every((p) => Math.abs(y(p) - y(v)) >= MIN_GAP)) placed.push(v);
    }
    return { lines: wanted.filter((v) => v !== 0), labels: placed };
  }

  function plot(svg, title, unit, names, rows, key, thr, phases, tmax) {
    svg.removeAttribute("data-waiting");
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    const W = 560, H = 190, L = 52, R = 62, T = 18, B = 24;
    const pw = W - L - R, ph = H - T - B;
    let ylim = symlog(thr, thr) * 1.6;
    for (const r of rows) for (const v of r[key]) ylim = Math.max(ylim, Math.abs(symlog(v, thr)) * 1.08);
    const x = (t) => L + (tmax > 0 ? (t / tmax) * pw : 0);
    const y = (v) => T + ph / 2 - (symlog(v, thr) / ylim) * (ph / 2);
    el("text", { x: L, y: 12 }, svg, title + " [" + unit + "], symmetric log scale");
    for (const p of phases) {
      el("rect", { x: x(p[0]), y: T, width: Math.max(1, x(p[1]) - x(p[0])), height: ph,
        fill: "#ffb000", "fill-opacity": 0.28 }, svg);
    }
    el("rect", { x: L, y: y(thr), width: pw, height: y(-thr) - y(thr), fill: "#2ca02c",
      "fill-opacity": 0.13 }, svg);
    el("line", { x1: L, x2: L + pw, y1: y(0), y2: y(0), stroke: "#000" }, svg);
    const ticks = yticks(thr, ylim, y);
    for (const v of ticks.lines) {
      const band = Math.abs(v) === thr;
      el("line", { x1: L - 3, x2: L + pw, y1: y(v), y2: y(v),
        stroke: band ? "#2ca02c" : "#ddd", "stroke-dasharray": band ? "4 3" : "" }, svg);
    }
    for (const v of ticks.labels) {
      el("text", { x: L - 5, y: y(v) + 3, "text-anchor": "end", class: "ytick" }, svg,
        String(+v.toPrecision(3)));
    }
    el("rect", { x: L, y: T, width: pw, height: ph, fill: "none", stroke: "#999" }, svg);
    const step = tmax > 60 ? 10 : tmax > 20 ? 5 : tmax > 8 ? 2 : 1;
    for (let t = 0; t <= tmax + 1e-9; t += step) {
      el("text", { x: x(t), y: H - 8, "text-anchor": "middle", class: "xtick" }, svg, String(t));
    }
    // the axis title in the right margin, clear of the last tick
    el("text", { x: L + pw + 12, y: H - 8, "text-anchor": "start", class: "xtitle" }, svg, "t [s]");
    for (let k = 0; k < 3; k++) {
      const pts = rows.map((r) => x(r.t_s).toFixed(1) + "," + y(r[key][k]).toFixed(1));
      if (pts.length) {
        el("polyline", { points: pts.join(" "), fill: "none", stroke: COLOURS[k],
          "stroke-width": 1.6, "data-n": pts.length }, svg);
        for (const r of rows) {
          el("circle", { cx: x(r.t_s), cy: y(r[key][k]), r: 2.5, fill: COLOURS[k] }, svg);
        }
      }
      el("line", { x1: W - R + 8, x2: W - R + 22, y1: T + 12 + 14 * k, y2: T + 12 + 14 * k,
        stroke: COLOURS[k], "stroke-width": 2 }, svg);
      el("text", { x: W - R + 26, y: T + 15 + 14 * k }, svg, names[k]);
    }
    svg.setAttribute("data-n", rows.length);
  }

  function render(st) {
    last = st;
    document.title = "cableref: " + st.state;
    $("title").textContent = st.title || "cableref live view";
    const badge = $("state");
    badge.dataset.state = st.state;
    badge.textContent = st.status && st.state === "stopped" ? "stopped: " + st.status : st.state;
    $("iteration").textContent = st.iteration === null ? "-" : st.iteration;
    $("moves").textContent = st.moves;
    $("tnow").textContent = Number(st.t_now).toFixed(1);
    $("message").textContent = st.message || "";
    $("correction").textContent = st.last_correction || "-";
    const thr = st.thresholds;
    if (thr) $("thr").textContent = thr.mm + " mm, " + thr.deg + " deg";
    if (st.target) {
      $("target").textContent = st.target.name + ": c = [" + st.target.c_mm.join(", ") + "] mm";
    }
    $("found").textContent = st.pattern_found === false
      ? "pattern not found in the last measured frame" : "";
    document.body.dataset.version = st.version;
    document.body.dataset.patternFound = String(st.pattern_found);
    showImage(st);
    const e = st.error;
    if (e) {
      for (let k = 0; k < 3; k++) {
        $("p" + k).textContent = fmt(e.dc_o_mm[k], 3);
        $("a" + k).textContent = fmt(e.euler_et_deg[k], 4);
      }
      for (const [bar, ratio, v] of [["pbar", "pratio", e.p], ["abar", "aratio", e.a]]) {
        const w = Math.min(100, (100 * Math.log10(1 + v)) / Math.log10(101));
        $(bar).style.width = w + "%";
        $(bar).className = v <= 1 ? "ok" : "";
        $(ratio).textContent = (v >= 100 ? v.toFixed(0) : v.toFixed(2)) + " x";
      }
    }
    const tbody = $("iters").tBodies[0];
    if (!st.rows.length) {
      while (tbody.firstChild) tbody.removeChild(tbody.firstChild);
      const cell = tbody.insertRow().insertCell();
      cell.colSpan = 10;
      cell.className = "wait";
      cell.textContent = st.mode === "view" ? "no run: iterations come with a referencing run"
        : "none yet: each measurement adds a row";
    } else if (tbody.querySelector("td.wait") || tbody.rows.length !== st.rows.length) {
      while (tbody.firstChild) tbody.removeChild(tbody.firstChild);
      for (const r of st.rows) {
        const tr = tbody.insertRow();
        const cells = [r.iteration, r.t_s.toFixed(1)]
          .concat(r.dc_o_mm.map((v) => fmt(v, 3)))
          .concat(r.euler_et_deg.map((v) => fmt(v, 4)))
          .concat([r.n_frames, r.correction]);
        for (const c of cells) tr.insertCell().textContent = c;
      }
    }
    let tmax = st.t_now || 0;
    for (const r of st.rows) tmax = Math.max(tmax, r.t_s);
    for (const p of st.phases) tmax = Math.max(tmax, p[1]);
    tmax = Math.max(tmax, 1);
    const titles = ["position error dc_O [mm]", "Euler angles of E^T [deg]"];
    if (thr && st.rows.length) {
      plot($("plot-pos"), "position error dc_O", "mm", ["x", "y", "z"], st.rows, "dc_o_mm",
        thr.mm, st.phases, tmax);
      plot($("plot-ang"), "Euler angles of E^T", "deg", ["a", "b", "c"], st.rows,
        "euler_et_deg", thr.deg, st.phases, tmax);
    } else {
      const why = st.status !== null ? "the run ended before its first measurement"
        : st.mode === "view" ? "no run: the plots fill during a referencing run"
        : !thr ? "waiting for the run to start"
        : "waiting for the first measurement (it ends the first window)";
      waiting($("plot-pos"), titles[0], why);
      waiting($("plot-ang"), titles[1], why);
    }
    const ended = st.status !== null || st.state === "halted";
    $("halt").disabled = ended || st.halt_requested;
  }

  // The camera box says what it waits for until the first image is there (never a black box).
  function showImage(st) {
    const img = $("live");
    const up = st && st.image_seq > 0 && img.naturalWidth > 0;
    if (up) img.dataset.shown = "1";
    $("live-wait").hidden = up;
    if (!up && st) {
      $("live-wait").textContent = st.status !== null ? "the run ended before its first image"
        : st.state === "waiting" ? "waiting for the camera: its first image comes once the run "
          + "has opened the cell and its target"
        : "waiting for the camera's first image...";
    }
  }
  setInterval(() => showImage(last), 250);

  function connect() {
    const es = new EventSource("events" + q);
    es.onopen = () => {
      $("conn").textContent = "connected";
      // the endless image only once the page is up (it would hold the page's load event)
      if (!$("live").src) $("live").src = "stream.mjpg" + q;
    };
    es.onmessage = (ev) => {
      render(JSON.parse(ev.data));
      $("conn").textContent = "connected, state version " + last.version;
    };
    es.onerror = () => {
      $("conn").textContent = last && last.status ? "the run has ended (" + last.status +
        "); the server is gone" : "connection lost; retrying...";
      if (last && last.status) es.close();
    };
  }

  $("halt").addEventListener("click", () => {
    $("halt").disabled = true;
    const headers = { "X-Cableref-Halt": "1" };
    if (token) headers["X-Cableref-Token"] = token;
    fetch("api/halt", { method: "POST", headers: headers })
      .then((r) => r.json())
      .then((r) => { if (r.error) $("message").textContent = "halt: " + r.error; })
      .catch((err) => { $("message").textContent = "HALT failed: " + err; $("halt").disabled = false; });
  });

  connect();
})();
