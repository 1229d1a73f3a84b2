// kneectl's live dashboard: a WebSocket of the feed's messages (kneectl.dashboard.feed) drawn
// with uPlot over a rolling window. window.kneectlDashboard holds counters for tests.
"use strict";
(function () {
  const WINDOW_S = 10;          // the plots' rolling window (s)
  const MAX_POINTS = 4000;      // per trace: WINDOW_S at 100 Hz, with room
  const dash = window.kneectlDashboard = { messages: 0, frames: 0, points: 0, redraws: 0,
                                           state: null, hello: null, end: null };
  const $ = (id) => document.getElementById(id);
  const fmt = (v, d) => (v === null || v === undefined) ? "-" : Number(v).toFixed(d);

  const series = { t: [], setpoint_deg: [], knee_deg: [], torque_nm: [],
                   load_prosthetic_bw: [], load_sound_bw: [], late_us: [] };
  // each plot fills its grid cell (the cell's inner width, borders excluded)
  function width(el) { return Math.max(320, el.clientWidth - 4); }
  function makePlot(el, title, ylabel, lines) {
    const opts = { title: title, width: width(el), height: 210,
                   scales: { x: { time: false } },
                   axes: [{ label: "t (s)" }, { label: ylabel }],
                   series: [{}].concat(lines.map(([label, color, dash]) =>
                     ({ label: label, stroke: color, width: 1.5, dash: dash, spanGaps: false }))) };
    return new uPlot(opts, [[]].concat(lines.map(() => [])), el);
  }
  const plots = {
    knee: [makePlot($("plot-knee"), "knee flexion", "deg",
                    [["set point (TG)", "#1565c0"], ["knee angle", "#212121", [5, 3]]]),
           ["setpoint_deg", "knee_deg"]],
    torque: [makePlot($("plot-torque"), "knee torque", "N·m, flexion +",
                      [["torque", "#6a1b9a"]]), ["torque_nm"]],
    load: [makePlot($("plot-load"), "foot load (heel + MP)", "body weights",
                    [["prosthetic foot", "#ef6c00"], ["sound foot", "#00838f"]]),
           ["load_prosthetic_bw", "load_sound_bw"]],
    late: [makePlot($("plot-late"), "loop lateness", "us", [["late", "#757575"]]),
           ["late_us"]],
  };
  window.addEventListener("resize", () => {
    for (const k in plots) plots[k][0].setSize({ width: width(plots[k][0].root.parentNode),
                                                 height: 210 });
  });

  function append(msg) {
    const n = msg.t.length;
    // a run started again (or a new stream): t goes back, start the window afresh
    if (n && series.t.length && msg.t[0] < series.t[series.t.length - 1] - 1.0) {
      for (const k in series) series[k].length = 0;
    }
    // a reconnect is sent the last message again: skip the points already drawn
    const last = series.t.length ? series.t[series.t.length - 1] : -Infinity;
    let from = 0;
    while (from < n && msg.t[from] <= last) from++;
    for (const k in series) {
      const v = msg[k] || [];
      for (let i = from; i < n; i++) series[k].push(v[i] === undefined ? null : v[i]);
    }
    const tEnd = series.t.length ? series.t[series.t.length - 1] : 0;
    let cut = 0;
    while (cut < series.t.length && (series.t[cut] < tEnd - WINDOW_S ||
           series.t.length - cut > MAX_POINTS)) cut++;
    if (cut) for (const k in series) series[k].splice(0, cut);
    dash.points += n - from;
  }
  let dirty = false;
  function redraw() {
    if (dirty) {
      for (const k in plots) {
        const [plot, keys] = plots[k];
        plot.setData([series.t].concat(keys.map((key) => series[key])));
      }
      dash.redraws++;
      dirty = false;
    }
    requestAnimationFrame(redraw);
  }
  requestAnimationFrame(redraw);

  function showState(s) {
    dash.state = s;
    $("portion").textContent = s.portion;
    $("phase").textContent = "0x" + s.phase_hex;
    $("tg-phase").textContent = s.tg_phase + " (" + fmt(s.cycle_fraction, 2) + ")";
    $("cadence").textContent = fmt(s.cadence_steps_per_min, 0);
    $("time").textContent = fmt(s.t_s, 2);
    $("loop-rate").textContent = fmt(s.loop_rate_hz, 0);
    $("late-p99").textContent = fmt(s.late_us_p99, 0);
    $("misses").textContent = s.deadline_misses === null ? "-" : s.deadline_misses;
    $("hazards").textContent = s.hazards_active === null ? "n/a on this stream"
      : (s.hazards_active.join(", ") || "none");
    $("hazards-started").textContent = s.hazards_started === null ? "n/a on this stream"
      : (s.hazards_started.join(", ") || "none");
    const safe = $("safe");
    safe.textContent = s.safe ? "SAFE STATE: " + s.safe_mode : "ok";
    safe.className = "badge " + (s.safe ? "safe" : "ok");
    safe.dataset.safe = s.safe ? "1" : "0";
    if (s.rows_skipped && !dash.end) {
      $("end").textContent = s.rows_skipped + " periods not drawn: the run outpaced the page " +
        "(--fast); the lines join across the gaps";
    }
  }
  function showHello(h) {
    dash.hello = h;
    $("source").textContent = h.source === "lsl" ? "LSL stream " + h.stream : "run";
    const facts = [];
    if (h.rate_hz) facts.push(h.rate_hz + " Hz" + (h.realtime ? " real time" : " fast"));
    if (h.prosthetic_side) facts.push("prosthesis " + h.prosthetic_side);
    if (h.mass_kg) facts.push(h.mass_kg + " kg");
    if (!h.running && !dash.end && !dash.frames) facts.push("waiting for the run");
    $("run-facts").textContent = facts.join(" · ");
  }

  function connect() {
    const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://")
                             + location.host + "/ws");
    ws.onopen = () => { $("connection").textContent = "live"; $("connection").className = "badge ok"; };
    ws.onclose = () => {
      $("connection").textContent = dash.end ? "run ended" : "disconnected";
      $("connection").className = "badge off";
      if (!dash.end) setTimeout(connect, 1000);
    };
    ws.onmessage = (ev) => {
      const msg = JSON.parse(ev.data);
      dash.messages++;
      if (msg.type === "hello") showHello(msg);
      else if (msg.type === "frames") {
        dash.frames++;
        append(msg);
        showState(msg.state);
        dirty = true;
      } else if (msg.type === "end") {
        dash.end = msg;
        $("end").textContent = "run ended: " + msg.stop_reason + ", " + msg.frames +
          " periods, safe state " + msg.safe_state_s + " s, hazards: " +
          (msg.hazard_codes.join(", ") || "none");
      } else if (msg.type === "error") {
        $("end").textContent = "feed error: " + msg.detail;
      }
    };
  }
  connect();
})();
