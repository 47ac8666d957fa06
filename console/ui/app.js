// The epw simulator console's page. Plain script, no build step: the server
// embeds this file and uPlot (from npm) in the binary. State for tests and
// curious people is kept in `window.epw`.
"use strict";

const MAX_POINTS = 36000; // per series in the page; the CSV keeps every row
const epw = (window.epw = {
  info: null,
  cols: {},
  plots: {},
  updates: 0,
  // The newest sample time the plots show (set at each redraw).
  drawnT: null,
  updateTimes: [],
  lastStatus: null,
  runId: null,
  sent: 0,
  refusedInPlace: 0,
  errors: {},
});

const $ = (id) => document.getElementById(id);
const fmt = (v, d = 2) => (v === null || v === undefined || Number.isNaN(v) ? "–" : Number(v).toFixed(d));

// ---------- numbers and fields ----------

function parseNumber(text) {
  const t = String(text).trim();
  if (t === "") return { error: "a number is needed" };
  if (!/^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/.test(t)) return { error: `not a number: "${t}"` };
  const v = Number(t);
  return Number.isFinite(v) ? { value: v } : { error: `not a number: "${t}"` };
}

function showError(field, reason) {
  const el = $(`err-${field}`);
  if (el) el.textContent = reason || "";
  const input = document.querySelector(`[name="${field}"]`);
  if (input) input.classList.toggle("bad", !!reason);
  if (reason) epw.errors[field] = reason;
  else delete epw.errors[field];
  updateButtons();
}

function clearErrors() {
  for (const f of Object.keys(epw.errors)) showError(f, "");
}

function formValues() {
  const params = {};
  for (const f of epw.info.param_fields) params[f.key] = $(`p-${f.key}`).value;
  return {
    params,
    duration_s: $("duration_s").value,
    slope_deg: $("slope_deg").value,
    controller: $("controller").value,
    speed: $("speed").value,
  };
}

async function post(path, body) {
  const r = await fetch(path, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body ?? {}) });
  let j = null;
  try {
    j = await r.json();
  } catch (_) {
    j = { ok: r.ok };
  }
  return { status: r.status, body: j };
}

// Checks the whole form with the server's rules (the scenario file's); shows
// every reason in place. Returns true when all is well.
let checkSeq = 0;
async function checkForm() {
  const seq = ++checkSeq;
  let localBad = false;
  for (const input of document.querySelectorAll("#params input, #duration_s")) {
    const p = parseNumber(input.value);
    showError(input.name, p.error);
    if (p.error) localBad = true;
  }
  const r = await post("/api/check", formValues());
  // An answer to an older check must not undo a newer one's marks.
  if (seq !== checkSeq) return !localBad && r.body && r.body.ok && Object.keys(epw.errors).length === 0;
  const errs = (r.body && r.body.errors) || {};
  for (const input of document.querySelectorAll("#params input, #duration_s, #slope_deg")) {
    if (errs[input.name] || !parseNumber(input.value).error) showError(input.name, errs[input.name] || "");
  }
  for (const f of ["controller", "speed"]) showError(f, errs[f] || "");
  return !localBad && r.body && r.body.ok;
}

let checkTimer = null;
function checkSoon() {
  clearTimeout(checkTimer);
  checkTimer = setTimeout(checkForm, 200);
}

function updateButtons() {
  const running = epw.lastStatus && epw.lastStatus.run && epw.lastStatus.run.state === "running";
  const live = epw.info && epw.info.mode === "live";
  const formBad = Object.keys(epw.errors).some((k) => k.startsWith("params.") || k === "duration_s" || k === "controller" || k === "speed");
  $("simulate").disabled = (!live && running) || formBad;
  $("stop").disabled = !running && !live;
}

// ---------- commands ----------

async function command(cmd, errField) {
  const r = await post("/api/command", cmd);
  epw.sent++;
  if (errField) showError(errField, r.body.ok ? "" : r.body.error || `refused (${r.status})`);
  return r.body.ok;
}

let stick = { x: 0, y: 0 };
let stickTimer = null;
let stickPending = null;
// Stick commands go one after another: each waits for the answer to the
// one before. Sent as separate requests they could arrive out of order,
// and an earlier deflection then overrode the centre that followed it
// (the stick stayed at -0.5 after the pad was let go).
let stickChain = Promise.resolve();
function sendStick(c) {
  stickChain = stickChain.then(() => command(c, "run"));
  return stickChain;
}
function setStick(x, y, immediate) {
  stick = { x, y };
  drawPad();
  highlightButton();
  // Full precision: a diagonal from the keys is exactly the named NE, NW, ….
  stickPending = { cmd: "joystick", x, y };
  if (immediate) {
    clearTimeout(stickTimer);
    stickTimer = null;
    const c = stickPending;
    stickPending = null;
    return sendStick(c);
  }
  if (!stickTimer) {
    stickTimer = setTimeout(() => {
      stickTimer = null;
      if (stickPending) sendStick(stickPending);
      stickPending = null;
    }, 50);
  }
}

function highlightButton() {
  for (const b of document.querySelectorAll("#joy-buttons button")) {
    const [x, y] = epw.info.positions[b.dataset.pos];
    b.classList.toggle("on", Math.abs(x - stick.x) < 1e-3 && Math.abs(y - stick.y) < 1e-3);
  }
}

function drawPad() {
  const c = $("pad"), g = c.getContext("2d"), r = c.width / 2;
  g.clearRect(0, 0, c.width, c.height);
  g.strokeStyle = "#ccd"; g.beginPath(); g.moveTo(r, 4); g.lineTo(r, c.height - 4); g.moveTo(4, r); g.lineTo(c.width - 4, r); g.stroke();
  g.fillStyle = "#234"; g.beginPath(); g.arc(r + stick.x * (r - 12), r - stick.y * (r - 12), 10, 0, 2 * Math.PI); g.fill();
}

function padEvents() {
  const c = $("pad");
  let dragging = false;
  const at = (e) => {
    const b = c.getBoundingClientRect(), r = b.width / 2;
    let x = (e.clientX - b.left - r) / (r - 12), y = -(e.clientY - b.top - r) / (r - 12);
    const n = Math.hypot(x, y);
    if (n > 1) { x /= n; y /= n; }
    setStick(Math.max(-1, Math.min(1, x)), Math.max(-1, Math.min(1, y)));
  };
  c.addEventListener("pointerdown", (e) => { dragging = true; c.setPointerCapture(e.pointerId); at(e); });
  c.addEventListener("pointermove", (e) => dragging && at(e));
  const up = () => { if (dragging) { dragging = false; setStick(0, 0, true); } };
  c.addEventListener("pointerup", up);
  c.addEventListener("pointercancel", up);
  // Arrow keys: held keys add up to a direction; all released is centre.
  const held = new Set();
  const keyStick = () => {
    let x = (held.has("ArrowRight") ? 1 : 0) - (held.has("ArrowLeft") ? 1 : 0);
    let y = (held.has("ArrowUp") ? 1 : 0) - (held.has("ArrowDown") ? 1 : 0);
    if (x && y) { x *= Math.SQRT1_2; y *= Math.SQRT1_2; }
    setStick(x, y, true);
  };
  document.addEventListener("keydown", (e) => {
    if (!e.key.startsWith("Arrow") || e.target.tagName === "INPUT" || e.target.tagName === "SELECT" || e.repeat) return;
    e.preventDefault();
    held.add(e.key);
    keyStick();
  });
  document.addEventListener("keyup", (e) => {
    if (!held.delete(e.key)) return;
    e.preventDefault();
    keyStick();
  });
}

// ---------- plots ----------

const PLOTS = [
  ["voltage", "Motor voltage (V)", [["vR", "V_R", "#c0392b"], ["vL", "V_L", "#2e64b0"]]],
  ["current", "Armature current (A)", [["iR", "i_R", "#c0392b"], ["iL", "i_L", "#2e64b0"]]],
  ["torque", "Motor torque and disturbance (N·m)", [["tqR", "τ_R", "#c0392b"], ["tqL", "τ_L", "#2e64b0"], ["dR", "load R", "#e08a80", [4, 3]], ["dL", "load L", "#80a0d8", [4, 3]]]],
  ["speedR", "Right wheel (rad/s)", [["yrefR", "desired", "#999", [6, 4]], ["wR", "actual", "#c0392b"]]],
  ["speedL", "Left wheel (rad/s)", [["yrefL", "desired", "#999", [6, 4]], ["wL", "actual", "#2e64b0"]]],
  ["error", "Speed error, desired − actual (rad/s)", [["eR", "e_R", "#c0392b"], ["eL", "e_L", "#2e64b0"]]],
  ["linear", "Linear velocity (m/s)", [["v", "v", "#1f7a3a"]]],
  ["rotation", "Rotation velocity (rad/s)", [["phidot", "φ̇", "#8e44ad"]]],
];

function makePlots() {
  for (const name of epw.info.plot_columns) epw.cols[name] = [];
  for (const [id, title, series] of PLOTS) {
    const el = $(`plot-${id}`);
    const opts = {
      title,
      width: Math.max(360, el.clientWidth - 8),
      height: 160,
      scales: { x: { time: false } },
      axes: [{ label: "t (s)", size: 34 }, { size: 50 }],
      series: [{ label: "t" }, ...series.map(([, label, stroke, dash]) => ({ label, stroke, dash, width: dash ? 2 : 1.5, spanGaps: false }))],
      legend: { live: false },
      cursor: { drag: { x: false, y: false } },
    };
    epw.plots[id] = { plot: new uPlot(opts, [[], ...series.map(() => [])], el), keys: series.map(([k]) => k) };
  }
}

let redrawQueued = false;
function queueRedraw() {
  if (redrawQueued) return;
  redrawQueued = true;
  requestAnimationFrame(() => {
    redrawQueued = false;
    const c = epw.cols;
    for (const p of Object.values(epw.plots)) p.plot.setData([c.t, ...p.keys.map((k) => c[k])]);
    drawPath2d();
    drawPath3d();
    epw.updates++;
    epw.drawnT = c.t.length ? c.t[c.t.length - 1] : null;
    const now = performance.now();
    epw.updateTimes.push(now);
    while (epw.updateTimes.length && epw.updateTimes[0] < now - 1000) epw.updateTimes.shift();
    $("st-rate").textContent = epw.updateTimes.length;
  });
}

function onData(m) {
  if (m.run !== epw.runId) {
    epw.runId = m.run;
    for (const k of Object.keys(epw.cols)) epw.cols[k] = [];
  }
  for (const [k, arr] of Object.entries(m.cols)) {
    const col = epw.cols[k];
    if (!col) continue;
    for (const v of arr) col.push(v === null ? null : v);
  }
  if (epw.cols.t.length > MAX_POINTS * 1.2) {
    const cut = epw.cols.t.length - MAX_POINTS;
    for (const k of Object.keys(epw.cols)) epw.cols[k].splice(0, cut);
  }
  queueRedraw();
}

function fit(points, w, h, pad) {
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const [x, y] of points) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  if (!Number.isFinite(x0)) { x0 = -1; x1 = 1; y0 = -1; y1 = 1; }
  const span = Math.max(x1 - x0, y1 - y0, 1);
  const s = Math.min((w - 2 * pad) / span, (h - 2 * pad) / span);
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  return (x, y) => [w / 2 + (x - cx) * s, h / 2 - (y - cy) * s];
}

function polyline(g, pts, map) {
  g.beginPath();
  pts.forEach(([x, y], i) => { const [u, v] = map(x, y); i ? g.lineTo(u, v) : g.moveTo(u, v); });
  g.stroke();
}

function drawPath2d() {
  const c = $("path2d"), g = c.getContext("2d"), { x, y, hd } = epw.cols;
  g.clearRect(0, 0, c.width, c.height);
  const pts = x.map((v, i) => [v, y[i]]);
  const map = fit(pts, c.width, c.height, 24);
  g.strokeStyle = "#2e64b0"; g.lineWidth = 1.5; polyline(g, pts, map);
  g.fillStyle = "#667"; g.font = "11px sans-serif"; g.fillText("top view: x →, y ↑ (m), equal scale", 6, c.height - 6);
  if (pts.length) {
    const i = pts.length - 1, [u, v] = map(x[i], y[i]), a = hd[i];
    g.strokeStyle = "#c0392b"; g.lineWidth = 2;
    g.beginPath(); g.moveTo(u, v); g.lineTo(u + 18 * Math.cos(a), v - 18 * Math.sin(a)); g.stroke();
    g.beginPath(); g.arc(u, v, 3, 0, 2 * Math.PI); g.fill();
  }
}

// A fixed oblique view (azimuth 40°, elevation 25°) of the world path; the
// ramp's rise shows as z.
function drawPath3d() {
  const c = $("path3d"), g = c.getContext("2d"), { x, y, z } = epw.cols;
  g.clearRect(0, 0, c.width, c.height);
  const az = (40 * Math.PI) / 180, el = (25 * Math.PI) / 180;
  const proj = (px, py, pz) => {
    const u = px * Math.cos(az) - py * Math.sin(az);
    const d = px * Math.sin(az) + py * Math.cos(az);
    return [u, pz * Math.cos(el) + d * Math.sin(el)];
  };
  let zmin = Infinity;
  for (const v of z) zmin = Math.min(zmin, v ?? Infinity);
  if (!Number.isFinite(zmin)) zmin = 0;
  const path = x.map((v, i) => proj(v, y[i], z[i]));
  const shadow = x.map((v, i) => proj(v, y[i], zmin));
  const map = fit(path.concat(shadow, [proj(0, 0, zmin)]), c.width, c.height, 24);
  g.lineWidth = 1;
  g.strokeStyle = "#ccd"; polyline(g, shadow, map);
  // axes at the start point
  const o = proj(0, 0, zmin), ax = [[proj(1, 0, zmin), "x"], [proj(0, 1, zmin), "y"], [proj(0, 0, zmin + 1), "z"]];
  g.strokeStyle = "#999"; g.fillStyle = "#667"; g.font = "11px sans-serif";
  for (const [p, label] of ax) { polyline(g, [o, p], map); const [u, v] = map(p[0], p[1]); g.fillText(label, u + 3, v); }
  g.strokeStyle = "#1f7a3a"; g.lineWidth = 1.8; polyline(g, path, map);
  g.fillText("world frame, 1 m axes; grey: shadow on the start level", 6, c.height - 6);
}

// ---------- status ----------

function onStatus(s) {
  epw.lastStatus = s;
  const run = s.run || {};
  $("st-run").textContent = run.state || "idle";
  $("st-time").textContent = fmt(run.t_s);
  if (s.voltage_v) { $("volt-R").textContent = fmt(s.voltage_v[0]); $("volt-L").textContent = fmt(s.voltage_v[1]); }
  if (s.joystick) $("stick").textContent = `${fmt(s.joystick[0])}, ${fmt(s.joystick[1])}`;
  if (s.slope_deg !== undefined) $("slope-now").textContent = fmt(s.slope_deg, 1);
  if (s.mode === "live") {
    const d = s.daemon;
    $("st-daemon").textContent = d ? `${d.state}${d.fault && d.fault !== "None" ? " · " + d.fault : ""}` : "not heard";
    $("st-bus").textContent = s.bus_load === null ? "–" : `${(s.bus_load * 100).toFixed(1)} %`;
    const k = s.counters || {};
    $("st-errors").textContent = `${(k.commands_rejected ?? 0) + (k.references_rejected ?? 0)} bad, ${k.commands_out_of_sequence ?? 0} out of sequence, ${k.tx_errors ?? 0} tx`;
  } else {
    // The simulation runs the daemon's own scan cycle: its state is real.
    const d = s.daemon;
    $("st-daemon").textContent = d ? `${d.state}${d.fault && d.fault !== "None" ? " · " + d.fault : ""} (simulated)` : "–";
    $("st-bus").textContent = "no bus";
    const k = s.counters || {};
    $("st-errors").textContent = `${k.rejected_steps ?? 0} rejected steps`;
  }
  renderDrive(s.drive);
  renderInputs(s.drive);
  renderResponses(s.responses);
  updateButtons();
}

// ---------- the drive panel: profile, battery, inhibit, faults ----------

function renderDrive(d) {
  epw.drive = d || null;
  if (!d) return;
  $("drv-profile").textContent = d.profile;
  $("drv-profiles").textContent = d.profiles ? `of ${d.profiles.join(", ")}` : "(epwd's list)";
  const b = d.battery || {};
  const lvl = $("drv-battery");
  lvl.textContent = b.level || "–";
  lvl.classList.toggle("warn", b.level === "Low" || b.level === "Limp" || b.level === "Critical");
  const parts = [];
  if (b.supply_v !== undefined) parts.push(`${fmt(b.supply_v)} V at the bridges`);
  if (b.state_of_charge !== undefined) parts.push(`${fmt(100 * b.state_of_charge, 0)} % charge`);
  if (b.speed_ratio !== undefined) parts.push(`speeds ${fmt(100 * b.speed_ratio, 0)} %`);
  $("drv-volts").textContent = parts.join(", ");
  const inh = $("drv-inhibit");
  inh.textContent = d.inhibit && d.inhibit.length ? d.inhibit.join(", ") : "none";
  inh.classList.toggle("warn", !!(d.inhibit && d.inhibit.length));
  const i = d.inputs || {};
  // The boxes follow the emulator, except just after the user changed one:
  // the change is held until a status frame reports it (or the command is
  // refused, or 5 s pass). A frame the server made before the simulation
  // applied the change can arrive after the command's answer; followed at
  // once, it flipped the box back (CI saw Playwright's check() fail so).
  const w = epw.inhibitWanted;
  if (w && (INHIBIT_BOXES.every(([, key]) => !!i[key] === w.v[key]) || performance.now() > w.until_ms)) epw.inhibitWanted = null;
  if (!epw.inhibitWanted) for (const [id, key] of INHIBIT_BOXES) $(id).checked = !!i[key];
  const list = $("drv-faults");
  const faults = d.faults || [];
  const key = JSON.stringify(faults);
  if (key !== epw.faultsKey) {
    epw.faultsKey = key;
    list.innerHTML = faults.length
      ? faults.slice().reverse().map((f) => `<li>${fmt(f.t_s, 2)} s: ${f.from ? f.from + " → " : ""}${f.to} (${f.cause})</li>`).join("")
      : `<li class="hint">none</li>`;
  }
}

// ---------- the inputs and the seat (issue 26) ----------

const SWITCHES = ["forward", "reverse", "left", "right", "select"];
const SEAT_CONTROLS = ["tilt_up", "tilt_down", "recline_up", "recline_down", "legs_up", "legs_down", "lift_up", "lift_down", "memory_1"];

function renderInputs(d) {
  const i = d && d.input;
  if (!i) return;
  $("in-kind").textContent = i.kind;
  $("in-mode").textContent = `(${i.mode})`;
  $("in-latched").textContent = i.latched;
  const s = d.seat;
  epw.seat = s || null;
  if (!s || !s.angle_deg) return;
  const [tilt, recline, legs, lift] = s.angle_deg;
  $("seat-tilt").textContent = fmt(tilt, 1);
  $("seat-recline").textContent = fmt(recline, 1);
  $("seat-legs").textContent = fmt(legs, 1);
  $("seat-lift").textContent = fmt(lift, 1);
  const band = $("seat-band");
  band.textContent = s.implausible ? `inhibited: the seat is implausible (${s.implausible}); reset` : s.silent ? "inhibited: the seat module is silent"
    : s.locked ? "locked: the seat is above its top band" : s.cap_m_s === null ? "the profile's top speed" : `at most ${fmt(s.cap_m_s, 2)} m/s`;
  band.classList.toggle("warn", s.locked || s.silent || !!s.implausible);
  drawSeat(s.angle_deg);
}

// The seat from the side, the chair facing right: the lift raises the
// seat, tilt turns seat and back together, recline the back, the leg rests
// swing up from hanging.
function drawSeat(a) {
  const c = $("seat-view");
  const g = c.getContext("2d");
  const rad = (d) => (d * Math.PI) / 180;
  const [tilt, recline, legs, lift] = a;
  g.clearRect(0, 0, c.width, c.height);
  g.lineWidth = 5; g.lineCap = "round"; g.strokeStyle = "#446";
  const base = { x: 90, y: 125 - 1.2 * lift };
  g.beginPath(); g.moveTo(60, 140); g.lineTo(140, 140); g.stroke();
  g.beginPath(); g.moveTo(100, 140); g.lineTo(base.x + 10, base.y); g.stroke();
  const seatLen = 70, backLen = 70, legLen = 50;
  const t = rad(tilt);
  const front = { x: base.x + (seatLen / 2) * Math.cos(t), y: base.y - (seatLen / 2) * Math.sin(t) };
  const rear = { x: base.x - (seatLen / 2) * Math.cos(t), y: base.y + (seatLen / 2) * Math.sin(t) };
  g.strokeStyle = "#2a6";
  g.beginPath(); g.moveTo(rear.x, rear.y); g.lineTo(front.x, front.y); g.stroke();
  const b = rad(90 + tilt + recline);
  g.beginPath(); g.moveTo(rear.x, rear.y); g.lineTo(rear.x + backLen * Math.cos(b), rear.y - backLen * Math.sin(b)); g.stroke();
  const l = rad(-90 + tilt + legs);
  g.beginPath(); g.moveTo(front.x, front.y); g.lineTo(front.x + legLen * Math.cos(l), front.y - legLen * Math.sin(l)); g.stroke();
}

function holdButton(id, press, release) {
  const el = $(id);
  el.addEventListener("pointerdown", (e) => { el.setPointerCapture(e.pointerId); el.classList.add("held"); press(); });
  const up = () => { if (!el.classList.contains("held")) return; el.classList.remove("held"); release(); };
  el.addEventListener("pointerup", up);
  el.addEventListener("pointercancel", up);
}

function inputEvents() {
  const held = Object.fromEntries(SWITCHES.map((k) => [k, false]));
  const sendSwitches = () => command({ cmd: "switches", ...held }, "inputs");
  for (const k of SWITCHES) holdButton(`sw-${k}`, () => { held[k] = true; sendSwitches(); }, () => { held[k] = false; sendSwitches(); });
  $("stop-switch-open").addEventListener("change", () => command({ cmd: "stop_switch", closed: !$("stop-switch-open").checked }, "inputs"));
  const slider = $("sip-puff");
  const sendPressure = () => { $("sip-puff-pa").textContent = slider.value; return command({ cmd: "sip_puff", pressure_pa: Number(slider.value) }, "inputs"); };
  slider.addEventListener("input", sendPressure);
  $("sip-puff-rest").addEventListener("click", () => { slider.value = "0"; sendPressure(); });
  const pads = ["back", "left", "right"];
  let mode = false;
  const sendPads = () => command({ cmd: "head_array", ...Object.fromEntries(pads.map((p) => [p, Number($(`pad-${p}`).value)])), mode }, "inputs");
  for (const p of pads) $(`pad-${p}`).addEventListener("input", sendPads);
  holdButton("pad-mode", () => { mode = true; sendPads(); }, () => { mode = false; sendPads(); });
  $("pads-rest").addEventListener("click", () => { for (const p of pads) $(`pad-${p}`).value = "0"; sendPads(); });
  for (const k of SEAT_CONTROLS) holdButton(`seat-${k}`, () => command({ cmd: "seat_control", control: k }, "seat"), () => command({ cmd: "seat_control", control: "none" }, "seat"));
}

function renderResponses(r) {
  if (!r) return;
  const key = JSON.stringify(r);
  if (key === epw.responsesKey) return;
  epw.responsesKey = key;
  epw.responses = r;
  $("responses").tBodies[0].innerHTML = r
    .map((t) => `<tr><td>${fmt(t.t_s, 2)}</td><td>${t.to}</td><td>${t.response_s === null ? "never" : fmt(t.response_s, 3)}</td><td>${t.settle_s === null ? "never" : fmt(t.settle_s, 3)}</td><td>${fmt(t.peak_accel_m_s2, 2)}</td><td>${fmt(t.peak_jerk_m_s3, 1)}</td></tr>`)
    .join("");
}

// The inhibit boxes and the emulator's input each one sets.
const INHIBIT_BOXES = [["inh-charger", "charger"], ["inh-seat", "seat_raised"], ["inh-external", "external"]];
const INHIBIT_HOLD_MS = 5000;

async function sendInhibit() {
  const v = Object.fromEntries(INHIBIT_BOXES.map(([id, key]) => [key, $(id).checked]));
  const wanted = { v, until_ms: performance.now() + INHIBIT_HOLD_MS };
  epw.inhibitWanted = wanted;
  const ok = await command({ cmd: "inhibit", ...v }, "drive");
  // Refused: the boxes follow the emulator again at the next frame.
  if (!ok && epw.inhibitWanted === wanted) epw.inhibitWanted = null;
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { $("st-conn").textContent = "connected"; $("st-conn").classList.add("ok"); };
  ws.onclose = () => {
    $("st-conn").textContent = "disconnected, retrying"; $("st-conn").classList.remove("ok");
    setTimeout(connect, 1000);
  };
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type === "data") onData(m);
    else if (m.type === "status") onStatus(m);
  };
}

// ---------- building the page ----------

function download(path, body, fallbackName) {
  return (async () => {
    const r = body === undefined ? await fetch(path) : await fetch(path, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body) });
    if (!r.ok) {
      let reason = `refused (${r.status})`;
      try { const j = await r.json(); reason = j.error || Object.values(j.errors || {}).join("; ") || reason; } catch (_) {}
      showError("download", reason);
      return false;
    }
    showError("download", "");
    const cd = r.headers.get("content-disposition") || "";
    const name = (cd.match(/filename="([^"]+)"/) || [])[1] || fallbackName;
    const url = URL.createObjectURL(await r.blob());
    const a = document.createElement("a");
    a.href = url; a.download = name; document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 5000);
    return true;
  })();
}

function buildDisturbances() {
  const box = $("dist");
  for (const [m, name] of [["R", "right"], ["L", "left"]]) {
    const d = document.createElement("div");
    d.className = "motor";
    d.innerHTML = `<b>${name} motor (${m})</b>
      <div class="row"><label>amplitude <input id="dist-${m}-amp" name="dist-${m}-amp" value="3" size="5" inputmode="decimal"> N·m</label></div>
      <div class="row"><label>start <input id="dist-${m}-start" name="dist-${m}-start" value="" size="5" inputmode="decimal" placeholder="t s"> s</label>
      <label><input type="checkbox" id="dist-${m}-now" checked> now</label></div>
      <div class="row"><label>duration <input id="dist-${m}-dur" name="dist-${m}-dur" value="2" size="5" inputmode="decimal"> s</label>
      <button type="button" id="dist-${m}-inject">Inject</button></div>
      <span class="err" id="err-dist-${m}"></span>`;
    box.appendChild(d);
  }
  for (const m of ["R", "L"]) {
    $(`dist-${m}-inject`).addEventListener("click", async () => {
      const field = `dist-${m}`;
      const amp = parseNumber($(`dist-${m}-amp`).value);
      const dur = parseNumber($(`dist-${m}-dur`).value);
      const now = $(`dist-${m}-now`).checked;
      const start = now ? { value: null } : parseNumber($(`dist-${m}-start`).value);
      const bad = amp.error ? `amplitude: ${amp.error}` : dur.error ? `duration: ${dur.error}` : start.error ? `start: ${start.error}` : "";
      if (bad) { epw.refusedInPlace++; showError(field, bad); return; }
      const cmd = { cmd: "disturb", motor: m, torque_nm: amp.value, duration_s: dur.value };
      if (start.value !== null) cmd.start_s = start.value;
      await command(cmd, field);
    });
  }
}

async function main() {
  epw.info = await (await fetch("/api/info")).json();
  const info = epw.info;
  $("mode").textContent = info.mode === "live" ? `live on ${info.live.interface}` : "simulation";
  document.body.dataset.mode = info.mode;
  const form = $("params");
  for (const f of info.param_fields) {
    const l = document.createElement("label");
    l.innerHTML = `<span title="${f.key}">${f.symbol}</span><input id="p-${f.key}" name="params.${f.key}" inputmode="decimal"><span>${f.unit}</span>
      <span class="err" id="err-params.${f.key}" style="grid-column:1/4"></span>`;
    form.appendChild(l);
    $(`p-${f.key}`).value = info.defaults.params[f.key];
  }
  $("duration_s").value = info.defaults.duration_s;
  $("slope_deg").value = info.defaults.slope_deg;
  for (const s of info.speeds) $("speed").insertAdjacentHTML("beforeend", `<option value="${s}">${s}</option>`);
  $("speed").value = info.defaults.speed;
  for (const el of document.querySelectorAll("#params input, #duration_s, #controller, #speed")) el.addEventListener("input", checkSoon);

  const grid = $("joy-buttons");
  for (const p of ["NW", "N", "NE", "W", "C", "E", "SW", "S", "SE"]) {
    const b = document.createElement("button");
    b.type = "button"; b.id = `joy-${p}`; b.dataset.pos = p; b.textContent = p;
    b.addEventListener("click", () => { const [x, y] = info.positions[p]; setStick(x, y, true); });
    grid.appendChild(b);
  }
  buildDisturbances();
  padEvents();
  drawPad();
  makePlots();

  $("slope_deg").addEventListener("keydown", async (e) => {
    if (e.key !== "Enter") return;
    e.preventDefault();
    const p = parseNumber($("slope_deg").value);
    if (p.error) { epw.refusedInPlace++; showError("slope_deg", p.error); return; }
    const ok = await checkForm();
    if (epw.errors.slope_deg) { epw.refusedInPlace++; return; }
    const running = epw.lastStatus && epw.lastStatus.run && (epw.lastStatus.run.state === "running" || info.mode === "live");
    if (running) await command({ cmd: "slope", deg: p.value }, "slope_deg");
    return ok;
  });

  $("simulate").addEventListener("click", async () => {
    if (!(await checkForm())) { epw.refusedInPlace++; return; }
    if (info.mode === "live") {
      // Live: a new recording (CSV and candump log) from now.
      const r = await post("/api/record");
      showError("run", r.body.ok ? "" : r.body.error || `refused (${r.status})`);
      return;
    }
    const r = await post("/api/simulate", formValues());
    if (!r.body.ok) {
      for (const [k, v] of Object.entries(r.body.errors || {})) showError(k, v);
      showError("run", r.body.error || "");
      return;
    }
    showError("run", "");
    stick = { x: 0, y: 0 }; drawPad(); highlightButton();
    $("pad").focus();
  });
  $("reset").addEventListener("click", () => command({ cmd: "reset_button", duration_ms: 200 }, "run"));
  $("profile-btn").addEventListener("click", () => command({ cmd: "profile_button", duration_ms: 200 }, "drive"));
  for (const [id] of INHIBIT_BOXES) $(id).addEventListener("change", sendInhibit);
  inputEvents();
  $("soc-set").addEventListener("click", async () => {
    const p = parseNumber($("soc").value);
    const bad = p.error || (p.value < 0 || p.value > 100 ? "must be in [0, 100] %" : "");
    if (bad) { epw.refusedInPlace++; showError("soc", bad); return; }
    showError("soc", "");
    await command({ cmd: "battery", state_of_charge: p.value / 100 }, "soc");
  });
  $("stop").addEventListener("click", async () => {
    await post("/api/stop");
    stick = { x: 0, y: 0 }; drawPad(); highlightButton();
  });
  $("save-scenario").addEventListener("click", async () => {
    if (!(await checkForm())) { epw.refusedInPlace++; return; }
    await download("/api/scenario.toml", formValues(), "console-run.toml");
  });
  $("download-csv").addEventListener("click", () => download("/api/run.csv", undefined, "epw-run.csv"));
  $("download-mcap").addEventListener("click", () => download("/api/run.mcap", undefined, "epw-run.mcap"));
  $("download-candump").addEventListener("click", () => download("/api/run.candump", undefined, "epw-run.candump.log"));
  $("download-candump").hidden = info.mode !== "live";
  if (info.mode === "live") {
    $("simulate").textContent = "Record";
    $("simulate").title = "start a new recording (CSV and candump log) from now; Stop centres the joystick and closes it";
    for (const el of document.querySelectorAll("#params input, #duration_s, #controller, #speed")) el.disabled = true;
    $("params-box").title = "The emulator runs with the parameters it was started with (--scenario); edit and save a scenario here.";
    for (const el of document.querySelectorAll("#params input")) el.disabled = false;
  }
  connect();
  updateButtons();
  window.addEventListener("resize", () => {
    for (const [id, p] of Object.entries(epw.plots)) p.plot.setSize({ width: Math.max(360, $(`plot-${id}`).clientWidth - 8), height: 160 });
  });
  epw.ready = true;
}

main().catch((e) => {
  document.body.insertAdjacentHTML("afterbegin", `<p class="err">The console failed to start: ${e}</p>`);
});
