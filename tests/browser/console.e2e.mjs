// End-to-end test of the simulator console in real headless Chromium
// (Debian's /usr/bin/chromium, driven by playwright-core from npm).
//
// Run by tests/tests/console_browser.rs (feature `browser`), which starts
// `epw console` and passes its URL:
//   node tests/browser/console.e2e.mjs URL OUT_DIR [live]
// Writes a screenshot, the downloaded CSV and scenario into OUT_DIR and
// prints one JSON line of findings; any failed check exits non-zero.
//
// New browser checks go here, as another step of `main`.
import { createRequire } from "node:module";
import { strict as assert } from "node:assert";
import fs from "node:fs";
import path from "node:path";
import { fileURLToPath } from "node:url";

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, "../../console/ui/package.json"));
const { chromium } = require("playwright-core");

const [url, outDir, modeArg] = process.argv.slice(2);
const live = modeArg === "live";
fs.mkdirSync(outDir, { recursive: true });
const findings = { mode: live ? "live" : "sim" };
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const log = (...a) => console.error("e2e:", ...a);

// Every wait on this host's clock is a failure detector, not a figure: the
// guest (live) runs on virtual time and the host may be loaded (another
// guest beside it made one 8 MB download take over 15 s), so they are long;
// a passing run never waits for them.
const HOST_WAIT_MS = 180000;

async function waitFor(page, fn, arg, what, timeout = HOST_WAIT_MS) {
  try {
    return await page.waitForFunction(fn, arg, { timeout, polling: 100 });
  } catch (e) {
    throw new Error(`timed out waiting for ${what}: ${e.message.split("\n")[0]}`);
  }
}

const last = (page, col) => page.evaluate((c) => { const a = window.epw.cols[c]; return a.length ? a[a.length - 1] : null; }, col);


// Plot redraws per second, over a window of this host's clock, and per
// second of the guest's clock (the emulator's time in the rows) when live.
// Returns [per host s, per guest s or null].
const updatesAndT = (page) => page.evaluate(() => { const t = window.epw.cols.t; return [window.epw.updates, t.length ? t[t.length - 1] : 0]; });
// Checks are anchored where a command took effect in the run's own rows,
// not where this host sent it: live, the guest runs on virtual time, and a
// command that a loaded host takes a while to deliver lands seconds of
// guest time later (a run beside another guest had the wheels at 0.3 rad/s
// "3 s after N", as this host counted it from the click).
// The first sample time after `after` at which `col` is at least `min`.
const effectAt = (page, col, after, min, what) =>
  waitFor(
    page,
    ([col, after, min]) => {
      const t = window.epw.cols.t, a = window.epw.cols[col];
      for (let i = 0; i < t.length; i++) if (t[i] > after && a[i] !== null && a[i] >= min) return t[i];
      return false;
    },
    [col, after, min],
    what,
  ).then((h) => h.jsonValue());
// Waits until the rows reach time `t`.
const rowsReach = (page, t, what) => waitFor(page, (t) => { const c = window.epw.cols.t; return c.length && c[c.length - 1] >= t; }, t, what);
// The mean of `col` over the samples with a <= t < b.
const meanBetween = (page, col, a, b) =>
  page.evaluate(([col, a, b]) => {
    const t = window.epw.cols.t, v = window.epw.cols[col];
    let n = 0, sum = 0;
    for (let i = 0; i < t.length; i++) if (t[i] >= a && t[i] < b && v[i] !== null) { sum += v[i]; n++; }
    return n ? sum / n : null;
  }, [col, a, b]);

async function updateRate(page, ms) {
  const [a, ta] = await updatesAndT(page);
  const w0 = Date.now();
  await sleep(ms);
  const [b, tb] = await updatesAndT(page);
  const perHost = ((b - a) * 1000) / (Date.now() - w0);
  return [perHost, live ? (tb > ta ? (b - a) / (tb - ta) : 0) : null, b - a];
}

// Whether the plots show every sample the page has received: after the
// browser's next frames, the newest sample drawn is the newest received.
const plotsCurrent = (page) =>
  page.evaluate(
    () =>
      new Promise((resolve) => {
        const t = window.epw.cols.t;
        const received = t.length ? t[t.length - 1] : null;
        requestAnimationFrame(() => requestAnimationFrame(() => resolve(received === null || window.epw.drawnT >= received)));
      }),
  );

async function badInputs(page) {
  // A negative mass, text in a number, a 95° slope: refused in place with
  // the reason, and nothing sent.
  const sentBefore = await page.evaluate(() => window.epw.sent);
  await page.fill("#p-mass_kg", "-150");
  await waitFor(page, () => (document.getElementById("err-params.mass_kg").textContent || "").includes("-150"), null, "the mass's reason");
  findings.mass_reason = await page.textContent("#err-params\\.mass_kg");
  assert.ok(await page.isDisabled("#simulate"), "Simulate must be disabled while a field is bad");
  await page.fill("#p-ra_ohm", "two point two");
  await waitFor(page, () => (document.getElementById("err-params.ra_ohm").textContent || "").includes("not a number"), null, "Ra's reason");
  findings.text_reason = await page.textContent("#err-params\\.ra_ohm");
  await page.fill("#slope_deg", "95");
  await page.press("#slope_deg", "Enter");
  await waitFor(page, () => (document.getElementById("err-slope_deg").textContent || "").includes("90"), null, "the slope's reason");
  findings.slope_reason = await page.textContent("#err-slope_deg");
  await page.fill("#dist-R-amp", "3 Nm");
  await page.click("#dist-R-inject");
  await waitFor(page, () => (document.getElementById("err-dist-R").textContent || "").includes("not a number"), null, "the amplitude's reason");
  const sentAfter = await page.evaluate(() => window.epw.sent);
  assert.equal(sentAfter, sentBefore, "a refused field must send no command");
  const badClass = await page.evaluate(() => ["p-mass_kg", "p-ra_ohm", "slope_deg"].map((id) => document.getElementById(id).classList.contains("bad")));
  assert.deepEqual(badClass, [true, true, true], "bad fields are marked");
  if (!live) {
    // Nothing reached a simulation either: none was started.
    const r = (await page.request.get(new URL("/api/run.csv", url).href)).status();
    assert.equal(r, 404, "no run may have started");
  }
  // Put them right again.
  await page.fill("#p-mass_kg", "150");
  await page.fill("#p-ra_ohm", "2.2");
  await page.fill("#dist-R-amp", "3");
  await page.fill("#slope_deg", "0");
  await waitFor(page, () => !document.getElementById("err-params.mass_kg").textContent && !document.getElementById("err-params.ra_ohm").textContent, null, "the reasons to clear");
}

// Holds a button down (pointer events, as a finger would) for `run_s` of
// the run's own time.
async function holdFor(page, id, run_s) {
  await page.hover(id);
  await page.mouse.down();
  const t = (await last(page, "t")) ?? 0;
  await rowsReach(page, t + run_s, `${id} held`);
  await page.mouse.up();
}

// Waits until the chair is at rest and Ready.
const atRest = (page, what) =>
  waitFor(page, () => { const c = window.epw.cols; const w = c.wR[c.wR.length - 1]; return window.epw.lastStatus.daemon.state === "Ready" && Math.abs(w) < 0.02; }, null, what);

// Issue 26: the seat view. Tilt held up for 2.5 s of the run: the view's
// tilt rises at its actuator's 4°/s (once parked on the brakes) and the
// drive's band follows (above 8°: 0.60 m/s); memory 1 held brings every
// actuator back down (within ±1°) and the profile's top speed back.
async function seatView(page) {
  await holdFor(page, "#seat-tilt_up", 2.5);
  await waitFor(page, () => Number(document.getElementById("seat-tilt").textContent) > 8.0, null, "the seat tilted past 8°");
  await waitFor(page, () => document.getElementById("seat-band").textContent.includes("0.60"), null, "the 0.60 m/s band");
  findings.seat_tilted = { tilt_deg: Number(await page.textContent("#seat-tilt")), band: await page.textContent("#seat-band") };
  await page.hover("#seat-memory_1");
  await page.mouse.down();
  await waitFor(page, () => Math.abs(Number(document.getElementById("seat-tilt").textContent)) <= 1.0, null, "memory 1: the seat down");
  await page.mouse.up();
  await waitFor(page, () => document.getElementById("seat-band").textContent === "the profile's top speed", null, "the profile's top speed again");
  findings.seat_memory = { tilt_deg: Number(await page.textContent("#seat-tilt")) };
  log("seat view: tilted", JSON.stringify(findings.seat_tilted), "memory 1", JSON.stringify(findings.seat_memory));
}

// Issue 26: the switch pad in the latched switches profile. A press of
// forward latches (the chair drives on with it let go); the stop switch
// opened (its wire broken) stops it, and StopSwitch is in the history;
// closed again, the chair waits at rest.
async function switchPad(page) {
  await waitFor(page, () => window.epw.drive.input.kind === "Switches" && window.epw.drive.input.mode === "Latched", null, "the switches profile");
  await holdFor(page, "#sw-forward", 0.1);
  await waitFor(page, () => window.epw.drive.input.latched === "Forward", null, "forward latched");
  const t = (await last(page, "t")) ?? 0;
  await rowsReach(page, t + 2.0, "2 s latched");
  const w = await last(page, "wR");
  assert.ok(w > 1.0, `a latched forward drives with the switch let go (wR ${w})`);
  await page.check("#stop-switch-open");
  await waitFor(page, () => (document.getElementById("drv-faults").textContent || "").includes("StopSwitch"), null, "the stop switch's stop in the history");
  await waitFor(page, () => { const c = window.epw.cols; return Math.abs(c.wR[c.wR.length - 1]) < 0.02; }, null, "at rest after the stop switch");
  assert.equal(await page.evaluate(() => window.epw.drive.input.latched), "None", "the latch ended");
  await page.uncheck("#stop-switch-open");
  await atRest(page, "Ready with the stop switch closed");
  findings.switch_pad = { latched_wR: w };
  log("switch pad: latched forward at wR", w, "; the stop switch stopped it");
}

// Issue 26: an input's slider in its profile: set to `value`, it drives
// forward (judged after 2 s of the run); its rest button stops the chair.
async function sliderDrives(page, kind, slider, value, rest, what, key) {
  await waitFor(page, (k) => window.epw.drive.input.kind === k, kind, `the ${kind} profile`);
  await page.$eval(slider, (el, v) => { el.value = v; el.dispatchEvent(new Event("input")); }, value);
  const t = (await last(page, "t")) ?? 0;
  await rowsReach(page, t + 2.0, `2 s of ${what}`);
  const w = await last(page, "wR");
  assert.ok(w > 1.0, `${what} drives forward (wR ${w})`);
  await page.click(rest);
  await atRest(page, `at rest once ${what} ends`);
  findings[key] = { wR: w };
  log(`${what}: wR`, w);
}

// The pressure slider in the sip-and-puff profile (momentary): a hard
// puff (3000 Pa) drives forward while held; back to rest, it stops.
const pressureSlider = (page) => sliderDrives(page, "SipPuff", "#sip-puff", "3000", "#sip-puff-rest", "a hard puff", "pressure_slider");

// The head array's back pad at 0.8 in its profile drives forward; back
// to rest, the chair stops.
const headPads = (page) => sliderDrives(page, "HeadArray", "#pad-back", "0.8", "#pads-rest", "the back pad", "head_pads");

async function main() {
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage"],
  });
  const context = await browser.newContext({ acceptDownloads: true, viewport: { width: 1500, height: 1100 } });
  const page = await context.newPage();
  page.setDefaultTimeout(HOST_WAIT_MS);
  const pageErrors = [];
  page.on("pageerror", (e) => pageErrors.push(String(e)));
  page.on("console", (m) => m.type() === "error" && pageErrors.push(m.text()));
  // A gate on the page's WebSocket, so a step can hold the server's frames
  // and hand the page one of its choosing (the race of a stale status frame,
  // made deterministic). Installed before the page's own script runs.
  await page.addInitScript(() => {
    const Native = window.WebSocket;
    const gate = { hold: false, queue: [], handler: null };
    gate.deliver = (data) => gate.handler({ data });
    gate.release = () => {
      gate.hold = false;
      for (const e of gate.queue.splice(0)) gate.handler(e);
    };
    window.__wsGate = gate;
    window.WebSocket = class extends Native {
      set onmessage(fn) {
        gate.handler = fn;
        super.onmessage = (e) => (gate.hold ? gate.queue.push(e) : fn(e));
      }
      get onmessage() {
        return gate.handler;
      }
    };
  });
  await page.goto(url);
  await waitFor(page, () => window.epw && window.epw.ready, null, "the page to start");
  await waitFor(page, () => document.getElementById("st-conn").textContent === "connected", null, "the WebSocket");
  log("page loaded");

  await badInputs(page);
  log("bad inputs refused in place");

  const runSeconds = Number(process.env.E2E_RUN_S || 40);
  if (!live) {
    await page.fill("#duration_s", String(runSeconds));
    await page.selectOption("#speed", "2");
    await page.selectOption("#controller", "clf");
    await page.click("#simulate");
    await waitFor(page, () => window.epw.lastStatus && window.epw.lastStatus.run.state === "running", null, "the run to start");
  }
  if (live) {
    // epwd reaches Ready by itself: the guest runs on virtual time, so no
    // host stall trips a timeout, and nothing here presses reset (a reset
    // would hide a fault this test must see).
    await waitFor(page, () => window.epw.lastStatus && window.epw.lastStatus.daemon, null, "epwd's status frame");
    try {
      await waitFor(page, () => ["Ready", "Driving", "Fault"].includes(window.epw.lastStatus.daemon.state), null, "epwd to be ready");
    } catch (e) {
      /* judged below, with the state in the message */
    }
    const d = await page.evaluate(() => window.epw.lastStatus.daemon);
    assert.ok(d.state === "Ready" || d.state === "Driving", `epwd must reach Ready by itself, without a reset (${JSON.stringify(d)})`);
    log("epwd", d.state);
    // A fresh recording from here (the button reads Record in live mode).
    const before = await page.evaluate(() => window.epw.lastStatus.run.id);
    await page.click("#simulate");
    await waitFor(page, (b) => window.epw.lastStatus.run.id > b && window.epw.lastStatus.run.state === "recording", before, "a new recording");
  }
  if (!live) {
    // The arrow keys and the drag pad move the stick; releasing centres it.
    const stickIs = (x, y) => waitFor(page, ([x, y]) => { const j = window.epw.lastStatus.joystick; return Math.abs(j[0] - x) < 0.02 && Math.abs(j[1] - y) < 0.02; }, [x, y], `the stick at ${x}, ${y}`);
    await page.focus("#pad");
    await page.keyboard.down("ArrowUp");
    await page.keyboard.down("ArrowRight");
    await stickIs(Math.SQRT1_2, Math.SQRT1_2);
    await page.keyboard.up("ArrowUp");
    await page.keyboard.up("ArrowRight");
    await stickIs(0, 0);
    const b = await page.locator("#pad").boundingBox();
    const r = b.width / 2;
    await page.mouse.move(b.x + r, b.y + r);
    await page.mouse.down();
    await page.mouse.move(b.x + r - 0.5 * (r - 12), b.y + r, { steps: 4 }); // half left
    await stickIs(-0.5, 0);
    await page.mouse.up();
    await stickIs(0, 0);
    findings.keys_and_pad = "ok";
    log("arrow keys and drag pad move the stick");
  }
  // Issue 15: the drive panel. The battery's level and the profile as epwd
  // reports them; simulated, the inhibit inputs, the seat view, and the
  // profile button at rest (six presses: round the shipped three and the
  // console's three alternative inputs, the switch pad, the pressure
  // slider and the head array's pads tried in theirs, back to the first).
  await waitFor(page, () => window.epw.drive && window.epw.drive.battery && window.epw.drive.battery.level === "Normal", null, "the battery's level");
  findings.drive_at_rest = await page.evaluate(() => window.epw.drive);
  if (!live) {
    assert.equal(await page.textContent("#drv-profile"), "outdoor");
    // A status frame the server made before the simulation applied the
    // change may reach the page after the command's answer: it must not
    // flip the box back. (CI once failed here: Playwright's check() saw
    // "Clicking the checkbox did not change its state".) The frames are
    // held, the box clicked, the answer awaited, and the frame from before
    // the click handed to the page; then the held frames go on in order.
    const stale = await page.evaluate(() => JSON.stringify(window.epw.lastStatus));
    assert.equal(JSON.parse(stale).drive.inputs.charger, false, "the charger is out before the click");
    const sent0 = await page.evaluate(() => { window.__wsGate.hold = true; return window.epw.sent; });
    await page.click("#inh-charger");
    await waitFor(page, (s0) => window.epw.sent > s0, sent0, "the inhibit command's answer");
    await page.evaluate((f) => window.__wsGate.deliver(f), stale);
    const keptChecked = await page.isChecked("#inh-charger");
    await page.evaluate(() => window.__wsGate.release());
    assert.ok(keptChecked, "a stale status frame must not uncheck the box the user just checked");
    findings.stale_frame_kept_box = keptChecked;
    await waitFor(page, () => window.epw.lastStatus.daemon.state === "Inhibited" && document.getElementById("drv-inhibit").textContent === "charger", null, "Inhibited by the charger");
    await waitFor(page, () => (document.getElementById("drv-faults").textContent || "").includes("Inhibited"), null, "the stop in the history");
    await page.uncheck("#inh-charger");
    await waitFor(page, () => window.epw.lastStatus.daemon.state === "Ready" && document.getElementById("drv-inhibit").textContent === "none", null, "Ready once the charger is out");
    await seatView(page);
    const seen = [];
    for (let k = 0; k < 6; k++) {
      const before = await page.textContent("#drv-profile");
      await page.click("#profile-btn");
      await waitFor(page, (b) => document.getElementById("drv-profile").textContent !== b, before, "the next profile");
      const name = await page.textContent("#drv-profile");
      seen.push(name);
      // A press holds the button for 200 ms of the run; the next one is a
      // new press only once this one is let go (the daemon acts on the
      // edge). Clicked at once, a second press fell inside the first and
      // changed nothing (seen in a fresh gate). A hand lets go between.
      const t = (await last(page, "t")) ?? 0;
      await rowsReach(page, t + 0.3, "the button let go");
      if (name === "switches") await switchPad(page);
      if (name === "sip-and-puff") await pressureSlider(page);
      if (name === "head-array") await headPads(page);
    }
    findings.profiles_seen = seen;
    assert.deepEqual(seen, ["indoor", "attendant", "switches", "sip-and-puff", "head-array", "outdoor"], "the button goes round the profiles at rest");
    log("drive panel: inhibit and profiles", JSON.stringify(seen));
  } else {
    assert.equal(await page.textContent("#drv-profile"), "#0", "epwd's first profile");
  }
  const t0 = await last(page, "t") ?? 0;
  const w0 = (await last(page, "wR")) ?? 0;
  // Press N: both wheel speeds rise towards the reference, judged 3 s after
  // the reference starts to rise in the rows.
  await page.click("#joy-N");
  const tN = await effectAt(page, "yrefR", t0, 0.01, "the reference to rise after N");
  await rowsReach(page, tN + 3.05, "3 s of run after N");
  const wR = await meanBetween(page, "wR", tN + 2.7, tN + 3.0), wL = await meanBetween(page, "wL", tN + 2.7, tN + 3.0);
  const yR = await meanBetween(page, "yrefR", tN + 2.9, tN + 3.0);
  findings.after_N = { wR, wL, yrefR: yR };
  assert.ok(wR > w0 + 1.0 && wL > 1.0, `wheel speeds must rise after N (R ${w0} → ${wR}, L ${wL})`);
  {
    // Live, the desired speed is epwd's, from its DriveReference frames
    // (the live test starts epwd with the paper's 0.5 m/s too).
    const want = await page.evaluate(() => window.epw.info.shaping.max_forward_m_s / Number(document.getElementById("p-wheel_radius_m").value));
    assert.ok(Math.abs(yR - want) < 0.01 * want, `the desired speed is full forward over r = ${want} rad/s (got ${yR})`);
  }
  log("N: wheels at", wR, wL);

  // Slope 4°, applied on Enter.
  const z0 = await last(page, "z");
  await page.fill("#slope_deg", "4");
  await page.press("#slope_deg", "Enter");
  await waitFor(page, () => window.epw.lastStatus && Math.abs(window.epw.lastStatus.slope_deg - 4) < 1e-9, null, "the slope to reach the plant");
  assert.equal(await page.textContent("#err-slope_deg"), "", "a good slope leaves no reason");
  const tSlope = await last(page, "t");
  await waitFor(page, (t) => { const c = window.epw.cols; return c.t[c.t.length - 1] > t + 2; }, tSlope, "2 s on the ramp");
  const z1 = await last(page, "z");
  findings.climb_m = z1 - z0;
  assert.ok(z1 - z0 > 0.03, `climbing the 4° ramp raises z (${z0} → ${z1})`);
  log("slope 4°: climbed", z1 - z0, "m");

  // A disturbance on the right motor, now, 3 N·m for 2 s.
  await page.fill("#dist-R-amp", "3");
  await page.fill("#dist-R-dur", "2");
  await page.check("#dist-R-now");
  const tClick = await last(page, "t");
  await page.click("#dist-R-inject");
  await waitFor(page, () => document.getElementById("err-dist-R").textContent === "", null, "the disturbance to be accepted");
  // Judged from where the load appears in the plant's rows: 0.5 s before it,
  // and 0.5–1 s into it.
  const tDist = await effectAt(page, "dR", tClick, 2.999, "the disturbance in the plant's rows");
  await rowsReach(page, tDist + 1.05, "1 s of disturbance");
  const vR0 = await meanBetween(page, "vR", tDist - 0.5, tDist), vL0 = await meanBetween(page, "vL", tDist - 0.5, tDist);
  const vR1 = await meanBetween(page, "vR", tDist + 0.5, tDist + 1.0), vL1 = await meanBetween(page, "vL", tDist + 0.5, tDist + 1.0);
  findings.disturbance = { vR_before: vR0, vR_during: vR1, vL_before: vL0, vL_during: vL1 };
  // It reached the plant: its load column shows 3 N·m on R, nothing on L.
  const dR = await meanBetween(page, "dR", tDist + 0.5, tDist + 1.0), dL = await meanBetween(page, "dL", tDist + 0.5, tDist + 1.0);
  findings.disturbance.load_nm = [dR, dL];
  assert.ok(Math.abs(dR - 3) < 1e-9 && dL === 0, `3 N·m on R and none on L in the plant's rows (${dR}, ${dL})`);
  // The controller answers it: the disturbed motor's voltage rises, by more
  // than the other's changes (the chassis couples them). Live, that is
  // epwd's answer over vcan, as the emulator applied it.
  assert.ok(vR1 - vR0 > 0.5 && Math.abs(vL1 - vL0) < vR1 - vR0, `the right motor's voltage rises against its load (R ${vR0} → ${vR1}, L ${vL0} → ${vL1})`);
  log("disturbance: V_R", vR0, "→", vR1);

  // Mid-run: a screenshot, and the plots' update rate.
  const shot = path.join(outDir, live ? "console-live-mid-run.png" : "console-mid-run.png");
  await page.screenshot({ path: shot, fullPage: true });
  findings.screenshot = shot;
  // The plots' rate. Simulated, the server paces the run on this host's
  // clock: at least 10 redraws a second of it, in every window. Live, the
  // guest runs on virtual time, faster or slower than this host (1.6–2.7
  // guest s per host s measured, idle time costing nothing), so a redraw
  // rate on either clock measures this host's load, not the page (a run
  // with the host compiling beside it had one 2 s window at 6.5 redraws a
  // guest second): live, the rates are figures, and the gate is that the
  // plots redraw in every window and show every sample received at its end.
  const judge = async (w) => {
    if (!live) return w[0] >= 10;
    return w[2] >= 1 && (await plotsCurrent(page));
  };
  const first = await updateRate(page, 3000);
  findings.plot_updates_per_s = first[0];
  assert.ok(await judge(first), `plots must update at least 10 times a second, or live follow the data (got ${JSON.stringify(first)})`);
  log("plots update", JSON.stringify(first), "(per host s, per guest s, redraws)");

  // Keep watching through the run (live: all of it; a simulation: until
  // 10 s of simulated time are left, then Stop before it ends by itself: a
  // 2 s window is 4 s of a run at 2×, more on a loaded host, so stopping at
  // 90 % of 40 s could find the run already finished and Stop disabled).
  const windows = [first];
  let failed = (await judge(first)) ? 0 : 1;
  // (t0 is when N was pressed; a simulation ends at runSeconds of its own.)
  const watchTo = live ? t0 + runSeconds : Math.max(t0 + 5, runSeconds - 10);
  while ((await last(page, "t")) < watchTo) {
    const w = await updateRate(page, 2000);
    windows.push(w);
    if (!(await judge(w))) failed++;
  }
  const rates = windows.map((w) => w[0]);
  findings.update_rates = rates;
  if (live) findings.update_rates_per_guest_s = windows.map((w) => w[1]);
  findings.watched_run_s = (await last(page, "t")) - t0;
  assert.ok(failed === 0, live ? `plots must follow the data in every window (${JSON.stringify(windows)})` : `plots must keep updating at ≥ 10/s through the run (${rates})`);
  findings.last_status = await page.evaluate(() => window.epw.lastStatus);
  if (!live) {
    // The response figures of the N move, measured on the run's rows.
    const r = await page.evaluate(() => window.epw.responses || []);
    findings.responses = r;
    // The N pressed after the keys and the pad: full forward from rest, a
    // response of at least the shaper's ramp (its window runs on through
    // the slope and the disturbance, which move the speed again), the
    // peak acceleration near the shaper's limit.
    const n = r.filter((t) => t.to === "N").pop();
    assert.ok(n && n.response_s !== null && n.response_s > 1.0 && n.peak_accel_m_s2 > 0.3 && n.peak_accel_m_s2 < 0.6, `the N move's response in the table (${JSON.stringify(r)})`);
    assert.ok((await page.locator("#responses tbody tr").count()) >= 1, "the table has rows");
  }
  if (live) {
    const d = findings.last_status.daemon;
    assert.ok(d && d.state === "Driving" && d.fault === "None", `epwd must still be driving at the end of the live run (${JSON.stringify(d)})`);
  }

  // Stop, then download the CSV and check its columns.
  await page.click("#stop");
  if (!live) await waitFor(page, () => ["stopped", "finished"].includes(window.epw.lastStatus.run.state), null, "the run to stop");
  else await sleep(300);
  const [dl] = await Promise.all([page.waitForEvent("download", { timeout: HOST_WAIT_MS }), page.click("#download-csv")]);
  const csvPath = path.join(outDir, live ? "console-live-run.csv" : "console-run.csv");
  await dl.saveAs(csvPath);
  const csv = fs.readFileSync(csvPath, "utf8").trim().split("\n");
  findings.csv = { path: csvPath, rows: csv.length - 1, header: csv[0].split(",") };
  if (live) {
    const [dl2] = await Promise.all([page.waitForEvent("download", { timeout: HOST_WAIT_MS }), page.click("#download-candump")]);
    const logPath = path.join(outDir, "console-live-run.candump.log");
    await dl2.saveAs(logPath);
    findings.candump = { path: logPath, lines: fs.readFileSync(logPath, "utf8").trim().split("\n").length };
  } else {
    const [dl3] = await Promise.all([page.waitForEvent("download", { timeout: HOST_WAIT_MS }), page.click("#save-scenario")]);
    const tomlPath = path.join(outDir, "console-run.toml");
    await dl3.saveAs(tomlPath);
    findings.scenario = tomlPath;
  }
  assert.deepEqual(pageErrors, [], "the page logged no errors");
  await browser.close();
  console.log(JSON.stringify(findings));
}

main().catch((e) => {
  console.error("e2e: FAILED:", e && e.stack ? e.stack : e);
  process.exit(1);
});
