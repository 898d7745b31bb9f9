// The bench panel's client: polls /api/state at 8 Hz, draws the PV read-back, the valve dial and the
// strip chart, and posts the person's commands. All state lives on the server: a reload, a lost
// connection or a second tab re-syncs from it (since=0 returns the whole graph). No input is
// judged here: the server validates and the page shows its answer.
"use strict";

const POLL_MS = 125;          // 8 Hz, the paper's read-back rate
const FETCH_TIMEOUT_MS = 2000;
const STRIP_S = 20;
const P_RANGE = [0, 260];     // mmHg: the sensor's 0-5 psi
const V_RANGE = [0, 350];     // mL

const st = {
  bootId: null, epoch: -1, seq: 0, msgSeq: 0, graph: [], latest: null, limits: null,
  filled: false, connected: false, failures: 0, pendingEnable: null, rbTimes: [],
};
const $ = (id) => document.getElementById(id);

function fmt(x, d) { return (x === null || x === undefined || Number.isNaN(x)) ? "\u2013" : Number(x).toFixed(d); }

async function api(path, body) {
  const ctl = new AbortController();
  const timer = setTimeout(() => ctl.abort(), FETCH_TIMEOUT_MS);
  try {
    const opts = body === undefined ? { signal: ctl.signal }
      : { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body), signal: ctl.signal };
    const r = await fetch(path, opts);
    const data = await r.json();
    return { status: r.status, data };
  } finally { clearTimeout(timer); }
}

function setConn(state, text) {
  const el = $("conn");
  el.className = "conn " + state;
  el.textContent = text;
  document.body.dataset.conn = state;
}

function showMessage(text, ok) {
  const el = $("message");
  el.textContent = text;
  el.className = "message " + (ok ? "ok" : "error");
}

async function post(path, body, what) {
  try {
    const { status, data } = await api(path, body);
    if (status === 200 && data.ok) { showMessage(what + ": " + (data.sent || "applied"), true); return true; }
    showMessage(data.error || ("refused (" + status + ")"), false);
    if (data.field) { const el = $(fieldInput(data.field)); if (el) el.classList.add("invalid"); }
  } catch (e) { showMessage("not sent: the panel server does not answer", false); }
  return false;
}

function fieldInput(field) {
  return { slope: "slope", intercept: "intercept", integrator: "integ-set", rate: "rate", stroke: "stroke",
           systole: "systole", orifice: "orifice" }[field];
}

function clearInvalid(form) { form.querySelectorAll("input").forEach((i) => i.classList.remove("invalid")); }

// ---- polling ------------------------------------------------------------------------------
async function poll() {
  try {
    let { data } = await api(`/api/state?since=${st.seq}&msg_since=${st.msgSeq}`);
    let full = false;
    const newBoot = data.boot_id !== st.bootId;
    if (newBoot) {  // first load or a restarted server: forget everything
      st.bootId = data.boot_id; st.msgSeq = 0; st.filled = false; $("log").innerHTML = "";
    }
    if (newBoot || data.graph_epoch !== st.epoch) {  // re-sync the whole graph from the server
      data = (await api(`/api/state?since=0&msg_since=${st.msgSeq}`)).data;
      full = true;
    }
    st.epoch = data.graph_epoch;
    apply(data, full);
    st.failures = 0;
    st.connected = true;
    setConn("live", "live");
  } catch (e) {
    st.failures += 1;
    st.connected = false;
    setConn(st.failures > 2 ? "lost" : "wait", st.failures > 2 ? "disconnected \u2013 retrying" : "reconnecting\u2026");
  }
  setTimeout(poll, POLL_MS);
}

function apply(d, full) {
  if (full) st.graph = d.graph.slice();
  else for (const row of d.graph) st.graph.push(row);
  if (st.graph.length > 6000) st.graph.splice(0, st.graph.length - 6000);
  st.seq = d.seq;
  st.latest = d.latest;
  const now = performance.now();
  for (const m of d.messages) addLog(m);
  st.msgSeq = d.msg_seq;
  render(d);
  document.body.dataset.seq = String(d.seq);
  document.body.dataset.points = String(st.graph.length);
  st.rbTimes.push([now, d.seq]);
  while (st.rbTimes.length > 1 && now - st.rbTimes[0][0] > 4000) st.rbTimes.shift();
}

function addLog(m) {
  const li = document.createElement("li");
  li.className = m.level;
  li.textContent = `${m.wall}  t=${m.t_s.toFixed(2)} s  ${m.text}`;
  const log = $("log");
  log.insertBefore(li, log.firstChild);
  while (log.childNodes.length > 200) log.removeChild(log.lastChild);
}

// ---- rendering ----------------------------------------------------------------------------
function render(d) {
  const L = d.latest;
  $("ctl-kind").textContent = d.sim.controller === "model" ? "bit-exact model" : d.sim.controller;
  $("sim-t").textContent = fmt(d.sim.t_s, 1);
  $("rtf").textContent = fmt(d.sim.rtf, 2);
  if (st.rbTimes.length > 1) {
    const [t0, s0] = st.rbTimes[0], [t1, s1] = st.rbTimes[st.rbTimes.length - 1];
    if (t1 > t0) $("rb-rate").textContent = fmt((s1 - s0) / ((t1 - t0) / 1000), 1);
  }
  const c = d.counts || {};
  $("nak-count").textContent = c.naks || 0;
  $("rej-count").textContent = c.rejected || 0;
  let frames = 0;
  for (const k in c) if (k.startsWith("frames_")) frames += c[k];
  $("frame-count").textContent = frames;
  if (d.sim.fault) showMessage("bench stopped: " + d.sim.fault, false);

  if (!st.filled) fillInputs(d);
  if (L) {
    $("valve-pct").textContent = fmt(L.valve_pct, 1);
    $("dac").textContent = L.dac;
    $("u-mv").textContent = fmt(L.u_mV, 0);
    const led = $("led");
    led.className = "led " + (L.overpressure || L.sensor_fault ? "fault" : (L.enabled ? "on" : "off"));
    led.dataset.state = L.enabled ? "on" : "off";
    $("led-text").textContent = L.overpressure ? "over-pressure: venting"
      : (L.sensor_fault ? "sensor fault: " + L.fault_names : (L.enabled ? "enabled" : "disabled"));
    const want = st.pendingEnable;
    if (want === null || want === L.enabled) { st.pendingEnable = null; $("enable").checked = L.enabled; }
    $("flags").textContent = flagNames(L.flags);
    $("rb-v").textContent = fmt(L.v_mL, 1);
    $("rb-vset").textContent = fmt(L.v_set_mL, 1);
    $("rb-p").textContent = fmt(L.p_fluid_mmHg, 1);
    $("rb-pa").textContent = fmt(L.p_air_mmHg, 1);
    $("eff-slope").textContent = L.curve_kind === 0 ? fmt(L.slope, 4) : "table";
    $("eff-intercept").textContent = L.curve_kind === 0 ? fmt(L.intercept, 2) : "\u2013";
    $("integ-readback").textContent = fmt(L.integ_mV, 2);
  }
  const f = d.fit || {};
  $("fit-all").textContent = f.all ? fmt(f.all.slope, 3) : "\u2013";
  $("fit-sys").textContent = f.systolic ? fmt(f.systolic.slope, 3) : "\u2013";
  $("fit-dia").textContent = f.diastolic ? fmt(f.diastolic.slope, 3) : "\u2013";
  $("fit-n").textContent = f.n || 0;
  drawPV(L);
  drawDial(L ? L.valve_pct : 0);
  drawStrip();
}

const FLAG_NAMES = [[1, "ENABLED"], [2, "OVERPRESSURE"], [4, "SAT_HIGH"], [8, "SAT_LOW"], [16, "WINDUP_HOLD"],
                    [32, "INTEG_LIMIT"], [64, "CURVE_SWAPPED"], [128, "TABLE_LOADING"], [256, "SENSOR_FAULT"]];
function flagNames(f) {
  const names = FLAG_NAMES.filter(([b]) => f & b).map(([, n]) => n);
  return names.length ? names.join(" ") : "none";
}

function fillInputs(d) {
  const L = d.latest;
  if (!L) return;
  $("slope").value = (d.requested && d.requested.slope !== null ? d.requested.slope : L.slope).toFixed(4);
  $("intercept").value = (d.requested && d.requested.intercept !== null ? d.requested.intercept : L.intercept).toFixed(2);
  $("rate").value = d.pump.rate_bpm;
  $("stroke").value = d.pump.stroke_mL;
  $("systole").value = d.pump.systole_pct;
  $("orifice").value = d.orifice_in2;
  st.filled = true;
}

function axes(ctx, W, H, m, xr, yr, xlab, ylab, xt, yt) {
  ctx.strokeStyle = "#333"; ctx.fillStyle = "#888"; ctx.lineWidth = 1; ctx.font = "11px sans-serif";
  const X = (x) => m.l + (x - xr[0]) / (xr[1] - xr[0]) * (W - m.l - m.r);
  const Y = (y) => H - m.b - (y - yr[0]) / (yr[1] - yr[0]) * (H - m.t - m.b);
  for (let x = xr[0]; x <= xr[1] + 1e-9; x += xt) {
    ctx.beginPath(); ctx.moveTo(X(x), Y(yr[0])); ctx.lineTo(X(x), Y(yr[1])); ctx.stroke();
    ctx.fillText(String(Math.round(x)), X(x) - 8, H - m.b + 14);
  }
  for (let y = yr[0]; y <= yr[1] + 1e-9; y += yt) {
    ctx.beginPath(); ctx.moveTo(X(xr[0]), Y(y)); ctx.lineTo(X(xr[1]), Y(y)); ctx.stroke();
    ctx.fillText(String(Math.round(y)), 4, Y(y) + 4);
  }
  ctx.fillStyle = "#aaa";
  ctx.fillText(xlab, W - m.r - ctx.measureText(xlab).width, H - 4);
  ctx.fillText(ylab, m.l + 4, m.t + 10);
  return [X, Y];
}

function drawPV(L) {
  const cv = $("pv"), ctx = cv.getContext("2d"), W = cv.width, H = cv.height;
  ctx.fillStyle = "#000"; ctx.fillRect(0, 0, W, H);
  const [X, Y] = axes(ctx, W, H, { l: 36, r: 10, t: 10, b: 26 }, P_RANGE, V_RANGE, "P fluid (mmHg)", "V (mL)", 50, 50);
  if (L && L.curve_kind === 0) {  // the set-point curve in effect, clamped to 50-300 mL as the firmware does
    ctx.strokeStyle = "#8c8c8c"; ctx.lineWidth = 3; ctx.beginPath();
    for (let i = 0; i <= 100; i++) {
      const p = P_RANGE[0] + i * (P_RANGE[1] - P_RANGE[0]) / 100;
      const v = Math.min(300, Math.max(50, L.intercept + L.slope * p));
      if (i === 0) ctx.moveTo(X(p), Y(v)); else ctx.lineTo(X(p), Y(v));
    }
    ctx.stroke();
  }
  const n = st.graph.length;
  for (let i = 0; i < n; i++) {
    const g = st.graph[i];
    const age = (n - 1 - i) / Math.max(1, Math.min(n, 400));
    ctx.fillStyle = `rgba(255,255,255,${Math.max(0.25, 1 - age).toFixed(2)})`;
    ctx.fillRect(X(g[2]) - 1.5, Y(g[3]) - 1.5, 3, 3);
  }
  if (n) {
    const g = st.graph[n - 1];
    ctx.strokeStyle = "#6fb3ff"; ctx.lineWidth = 2; ctx.beginPath();
    ctx.arc(X(g[2]), Y(g[3]), 5, 0, 2 * Math.PI); ctx.stroke();
  }
}

function drawDial(pct) {
  const cv = $("dial"), ctx = cv.getContext("2d"), W = cv.width, H = cv.height;
  ctx.clearRect(0, 0, W, H);
  const cx = W / 2, cy = H - 24, r = Math.min(W / 2 - 16, H - 40);
  const ang = (p) => Math.PI + (Math.max(-100, Math.min(100, p)) + 100) / 200 * Math.PI;
  ctx.lineWidth = 14;
  ctx.strokeStyle = "#7a2b2b"; ctx.beginPath(); ctx.arc(cx, cy, r, ang(-100), ang(0)); ctx.stroke();
  ctx.strokeStyle = "#2b6a45"; ctx.beginPath(); ctx.arc(cx, cy, r, ang(0), ang(100)); ctx.stroke();
  ctx.fillStyle = "#ccc"; ctx.font = "11px sans-serif"; ctx.lineWidth = 2; ctx.strokeStyle = "#ccc";
  for (let p = -100; p <= 100; p += 25) {
    const a = ang(p), x1 = cx + Math.cos(a) * (r - 12), y1 = cy + Math.sin(a) * (r - 12);
    const x2 = cx + Math.cos(a) * (r + 8), y2 = cy + Math.sin(a) * (r + 8);
    ctx.beginPath(); ctx.moveTo(x1, y1); ctx.lineTo(x2, y2); ctx.stroke();
    if (p % 50 === 0) ctx.fillText(String(p), cx + Math.cos(a) * (r - 30) - 10, cy + Math.sin(a) * (r - 30) + 4);
  }
  ctx.fillText("vent", cx - r - 4, cy + 16); ctx.fillText("fill", cx + r - 14, cy + 16);
  const a = ang(pct || 0);
  ctx.strokeStyle = "#ffd24d"; ctx.lineWidth = 3; ctx.beginPath(); ctx.moveTo(cx, cy);
  ctx.lineTo(cx + Math.cos(a) * (r - 4), cy + Math.sin(a) * (r - 4)); ctx.stroke();
  ctx.fillStyle = "#ffd24d"; ctx.beginPath(); ctx.arc(cx, cy, 6, 0, 2 * Math.PI); ctx.fill();
}

function drawStrip() {
  const cv = $("strip"), ctx = cv.getContext("2d"), W = cv.width, H = cv.height;
  ctx.fillStyle = "#000"; ctx.fillRect(0, 0, W, H);
  const n = st.graph.length;
  const tEnd = n ? st.graph[n - 1][1] : STRIP_S;
  const tr = [Math.max(0, tEnd - STRIP_S), Math.max(STRIP_S, tEnd)];
  const [X, Y] = axes(ctx, W, H, { l: 36, r: 10, t: 10, b: 24 }, [tr[0], tr[1]], [0, 350], "t (s)", "", 5, 50);
  const series = [[2, "#ffb347"], [3, "#ffffff"], [4, "#8c8c8c"]];
  for (const [col, colour] of series) {
    ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.beginPath();
    let started = false;
    for (let i = 0; i < n; i++) {
      const g = st.graph[i];
      if (g[1] < tr[0]) continue;
      if (!started) { ctx.moveTo(X(g[1]), Y(g[col])); started = true; } else ctx.lineTo(X(g[1]), Y(g[col]));
    }
    ctx.stroke();
  }
}

// ---- controls -----------------------------------------------------------------------------
function wire() {
  $("curve-form").addEventListener("submit", (ev) => {
    ev.preventDefault(); clearInvalid(ev.target);
    post("/api/curve", { slope: $("slope").value, intercept: $("intercept").value }, "curve");
  });
  $("integ-form").addEventListener("submit", (ev) => {
    ev.preventDefault(); clearInvalid(ev.target);
    post("/api/integrator", { value_mV: $("integ-set").value }, "integrator");
  });
  $("pump-form").addEventListener("submit", (ev) => {
    ev.preventDefault(); clearInvalid(ev.target);
    post("/api/pump", { rate_bpm: $("rate").value, stroke_mL: $("stroke").value, systole_pct: $("systole").value }, "pump");
  });
  $("orifice-form").addEventListener("submit", (ev) => {
    ev.preventDefault(); clearInvalid(ev.target);
    post("/api/orifice", { area_in2: $("orifice").value }, "orifice");
  });
  $("enable").addEventListener("change", async (ev) => {
    const on = ev.target.checked;
    st.pendingEnable = on;
    const ok = await post("/api/enable", { on }, "controller");
    if (!ok) st.pendingEnable = null;
  });
  $("reset-graph").addEventListener("click", () => post("/api/reset_graph", {}, "graph reset"));
}

async function init() {
  wire();
  setConn("wait", "connecting\u2026");
  try { st.limits = (await api("/api/limits")).data; } catch (e) { /* the poll loop reports it */ }
  if (st.limits) {
    for (const [field, id] of Object.entries({ slope: "slope", intercept: "intercept", integrator: "integ-set",
      rate: "rate", stroke: "stroke", systole: "systole", orifice: "orifice" })) {
      const l = st.limits[field];
      $(id).title = `${l.min} to ${l.max} ${l.unit}`;
    }
  }
  poll();
}

init();
