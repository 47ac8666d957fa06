//! The console's HTTP API against the real binary (`epw console` on a
//! free loopback port), with a plain HTTP/1.1 client: what the page relies
//! on, on any machine, without a browser. The browser end to end is
//! `tests/tests/console_browser.rs`.

use epw_model::trace::{CSV_HEADER, write_row};
use epw_plant::scenario::Scenario;
use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Console {
    child: Child,
    addr: String,
    _dir: TempDir,
}

struct TempDir(std::path::PathBuf);
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl Drop for Console {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(ui: &str) -> (Console, std::process::ChildStderr) {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("epw-console-api-{}-{n}", std::process::id()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_epw"))
        .args(["console", "--ui", ui, "--data-dir"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let url = line.trim().strip_prefix("console: http://").unwrap_or_else(|| panic!("{line:?}")).trim_end_matches('/').to_string();
    let stderr = child.stderr.take().unwrap();
    let addr = url.replace("0.0.0.0", "127.0.0.1");
    (Console { child, addr, _dir: TempDir(dir) }, stderr)
}

/// One request; returns the status and the body.
fn http(c: &Console, method: &str, path: &str, body: Option<&str>) -> (u16, String) {
    http_with(c, method, path, &format!("Host: {}\r\nContent-Type: application/json\r\n", c.addr), body)
}

/// One request with these header lines (each ending in CRLF).
fn http_with(c: &Console, method: &str, path: &str, headers: &str, body: Option<&str>) -> (u16, String) {
    let mut s = TcpStream::connect(&c.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let body = body.unwrap_or("");
    write!(s, "{method} {path} HTTP/1.1\r\n{headers}Connection: close\r\nContent-Length: {}\r\n\r\n{body}", body.len()).unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let text = String::from_utf8_lossy(&raw).to_string();
    let (head, rest) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let status = head.split_whitespace().nth(1).and_then(|v| v.parse().ok()).unwrap_or(0);
    let chunked = head.to_ascii_lowercase().contains("transfer-encoding: chunked");
    (status, if chunked { dechunk(rest) } else { rest.to_string() })
}

/// GET `path`'s body as bytes (the MCAP download is binary).
fn get_bytes(c: &Console, path: &str) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(&c.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n", c.addr).unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let end = raw.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let head = String::from_utf8_lossy(&raw[..end]).to_ascii_lowercase();
    let status = head.split_whitespace().nth(1).and_then(|v| v.parse().ok()).unwrap_or(0);
    let mut body = raw[end + 4..].to_vec();
    if head.contains("transfer-encoding: chunked") {
        let (mut out, mut at) = (Vec::new(), 0);
        while let Some(nl) = body[at..].windows(2).position(|w| w == b"\r\n") {
            let n = usize::from_str_radix(std::str::from_utf8(&body[at..at + nl]).unwrap().trim(), 16).unwrap_or(0);
            if n == 0 {
                break;
            }
            out.extend_from_slice(&body[at + nl + 2..at + nl + 2 + n]);
            at += nl + 2 + n + 2;
        }
        body = out;
    }
    (status, body)
}

fn dechunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        if n == 0 {
            break;
        }
        out.push_str(&rest[..n]);
        s = &rest[n + 2..];
    }
    out
}

fn json_of(s: &str) -> Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("{e}: {s}"))
}

fn form(duration_s: &str) -> Value {
    json!({"params": {}, "duration_s": duration_s, "slope_deg": "0", "controller": "clf-observer", "speed": "10"})
}

#[test]
fn the_page_and_its_library_are_served_from_the_binary() {
    let (c, _stderr) = start("127.0.0.1:0");
    let (st, page) = http(&c, "GET", "/", None);
    assert_eq!(st, 200);
    assert!(page.contains("epw simulator console") && page.contains("/vendor/uPlot.iife.min.js"));
    let (st, js) = http(&c, "GET", "/vendor/uPlot.iife.min.js", None);
    assert_eq!(st, 200);
    let vendored = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../console/ui/vendor/uPlot.iife.min.js")).unwrap();
    assert_eq!(js, vendored, "uPlot comes from the binary, not a CDN");
    let (st, info) = http(&c, "GET", "/api/info", None);
    assert_eq!(st, 200);
    let info = json_of(&info);
    assert_eq!(info["mode"], "sim");
    assert_eq!(info["param_fields"].as_array().unwrap().len(), 19);
    assert_eq!(info["defaults"]["params"]["mass_kg"], "150.0");
}

#[test]
fn bad_input_is_refused_with_its_reason_and_starts_nothing() {
    let (c, _stderr) = start("127.0.0.1:0");
    let mut f = form("1");
    f["params"]["mass_kg"] = json!("-150");
    f["slope_deg"] = json!("95");
    f["params"]["ra_ohm"] = json!("abc");
    let (st, r) = http(&c, "POST", "/api/check", Some(&f.to_string()));
    assert_eq!(st, 200);
    let r = json_of(&r);
    assert_eq!(r["ok"], false);
    assert!(r["errors"]["params.mass_kg"].as_str().unwrap().contains("-150"), "{r}");
    assert!(r["errors"]["slope_deg"].as_str().unwrap().contains("90"), "{r}");
    assert!(r["errors"]["params.ra_ohm"].as_str().unwrap().contains("not a number"), "{r}");
    let (st, _) = http(&c, "POST", "/api/simulate", Some(&f.to_string()));
    assert_eq!(st, 422);
    assert_eq!(http(&c, "GET", "/api/run.csv", None).0, 404, "no run started");
    // Commands: malformed, out of range, and with no run going.
    let (st, r) = http(&c, "POST", "/api/command", Some("{\"cmd\":\"joystick\",\"x\":\"up\"}"));
    assert_eq!(st, 400);
    assert!(r.contains("bad command"), "{r}");
    let (st, r) = http(&c, "POST", "/api/command", Some("{\"cmd\":\"slope\",\"deg\":95}"));
    assert_eq!(st, 422);
    assert!(r.contains("90"), "{r}");
    let (st, r) = http(&c, "POST", "/api/command", Some("{\"cmd\":\"joystick\",\"x\":0,\"y\":1}"));
    assert_eq!(st, 409);
    assert!(r.contains("Simulate"), "{r}");
    // The two it refused itself (malformed, out of range) never reached a simulation.
    assert_eq!(json_of(&http(&c, "GET", "/api/info", None).1)["commands_refused_here"], 2);
    assert_eq!(http(&c, "POST", "/api/record", None).0, 409, "recording is live mode's");
}

#[test]
fn a_run_saved_as_a_scenario_repeats_exactly_in_the_lockstep_simulator() {
    let (c, _stderr) = start("127.0.0.1:0");
    let f = form("3");
    let (st, r) = http(&c, "POST", "/api/simulate", Some(&f.to_string()));
    assert_eq!(st, 200, "{r}");
    std::thread::sleep(Duration::from_millis(30));
    for cmd in [
        json!({"cmd": "joystick", "x": 0.0, "y": 1.0}),
        json!({"cmd": "disturb", "motor": "R", "torque_nm": 2.5, "duration_s": 0.05}),
        json!({"cmd": "disturb", "motor": "L", "torque_nm": -1.0, "duration_s": 0.1, "start_s": 2.0}),
    ] {
        let (st, r) = http(&c, "POST", "/api/command", Some(&cmd.to_string()));
        assert_eq!(st, 200, "{cmd}: {r}");
    }
    // A run going refuses another Simulate.
    assert_eq!(http(&c, "POST", "/api/simulate", Some(&f.to_string())).0, 409);
    let t0 = Instant::now();
    let csv = loop {
        let (st, body) = http(&c, "GET", "/api/run.csv", None);
        if st == 200 {
            break body;
        }
        assert_eq!(st, 409, "{body}");
        assert!(t0.elapsed() < Duration::from_secs(20), "the 3 s run at 10× did not finish");
        std::thread::sleep(Duration::from_millis(50));
    };
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], CSV_HEADER);
    assert_eq!(lines.len(), 3001, "every 1 ms row of 3 s");
    // Issue 27: the same run as MCAP, read by the mcap readers (no one here
    // wrote them) to the CSV's values.
    let (st, mcap) = get_bytes(&c, "/api/run.mcap");
    assert_eq!(st, 200, "{}", String::from_utf8_lossy(&mcap));
    let dir = std::env::temp_dir().join(format!("epw-console-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("run.mcap"), &mcap).unwrap();
    std::fs::write(dir.join("run.csv"), &csv).unwrap();
    let venv = concat!(env!("CARGO_MANIFEST_DIR"), "/../target/py/bin/python3");
    let py = std::env::var("EPW_PYTHON")
        .unwrap_or_else(|_| if std::path::Path::new(venv).exists() { venv.to_string() } else { "python3".into() });
    let check = std::process::Command::new(&py)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mcap_check.py"))
        .arg(dir.join("run.mcap"))
        .arg("--csv")
        .arg(dir.join("run.csv"))
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    assert!(check.status.success() && text.contains("/odom: 3000 messages"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
    let (st, toml) = http(&c, "POST", "/api/scenario.toml", Some(&f.to_string()));
    assert_eq!(st, 200);
    let s = Scenario::parse(&toml).unwrap_or_else(|e| panic!("{e}\n{toml}"));
    assert_eq!(s.joystick.len(), 1);
    assert_eq!(s.disturbances.len(), 2);
    assert_eq!(s.disturbances[1].start_s, 2.0);
    // The same run, from the file, in the lockstep simulator: the same rows.
    let replay = epw_tools::sim::run(&s, epw_control::ControllerKind::ClfObserver);
    let mut text = Vec::new();
    for r in &replay.rows {
        write_row(&mut text, r).unwrap();
    }
    let text = String::from_utf8(text).unwrap();
    let replayed: Vec<&str> = text.lines().collect();
    assert_eq!(replayed.len(), 3000);
    for (n, (a, b)) in lines[1..].iter().zip(&replayed).enumerate() {
        assert_eq!(a, b, "row {n} differs between the console's run and its saved scenario");
    }
}

#[test]
fn a_non_loopback_address_is_served_with_a_warning() {
    let (c, stderr) = start("0.0.0.0:0");
    let mut warned = false;
    for line in BufReader::new(stderr).lines().take(20) {
        let line = line.unwrap_or_default();
        if line.contains("non-loopback") && line.contains("no login") {
            warned = true;
            break;
        }
    }
    assert!(warned, "the console must warn when bound beyond loopback");
    assert_eq!(http(&c, "GET", "/api/info", None).0, 200);
}

#[test]
fn the_console_outlives_its_closed_output() {
    // Its stdout and stderr pipes closed (a terminal gone, a journal
    // restarted): the console goes on serving and running.
    let (c, stderr) = start("127.0.0.1:0");
    drop(stderr);
    let (st, r) = http(&c, "POST", "/api/simulate", Some(&form("1").to_string()));
    assert_eq!(st, 200, "{r}");
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(http(&c, "GET", "/api/info", None).0, 200, "still serving after logging to a closed stderr");
}

/// Issue 13, item 13: the console is a web server on the user's machine,
/// and any page the user visits can send it requests. Another site's page
/// is refused: its Origin, a Host that is a name (DNS rebinding), a command
/// that is not JSON (what a page may post without asking). Counted.
#[test]
fn requests_from_other_sites_are_refused() {
    let (c, _stderr) = start("127.0.0.1:0");
    let port = c.addr.rsplit(':').next().unwrap().to_string();
    let cmd = Some("{\"cmd\":\"joystick\",\"x\":0,\"y\":1}");
    let json_ct = "Content-Type: application/json\r\n";
    // Another site's page posting a command, stopping a run, opening /ws.
    let evil = format!("Host: {}\r\nOrigin: http://evil.example\r\n{json_ct}", c.addr);
    let (st, r) = http_with(&c, "POST", "/api/command", &evil, cmd);
    assert_eq!(st, 403, "{r}");
    assert!(r.contains("another site"), "{r}");
    assert_eq!(http_with(&c, "POST", "/api/stop", &evil, None).0, 403);
    let ws = format!(
        "Host: {}\r\nOrigin: http://evil.example\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n",
        c.addr
    );
    assert_eq!(http_with(&c, "GET", "/ws", &ws, None).0, 403, "a WebSocket from another site");
    // DNS rebinding: the page's own name resolving to 127.0.0.1.
    let rebound = format!("Host: evil.example:{port}\r\n{json_ct}");
    assert_eq!(http_with(&c, "GET", "/api/info", &rebound, None).0, 421);
    assert_eq!(http_with(&c, "GET", "/", &rebound, None).0, 421, "not even the page");
    // A command as text/plain or a form: refused before it is read.
    let text = format!("Host: {}\r\nContent-Type: text/plain\r\n", c.addr);
    let (st, r) = http_with(&c, "POST", "/api/command", &text, cmd);
    assert_eq!(st, 415, "{r}");
    let form_ct = format!("Host: {}\r\nContent-Type: application/x-www-form-urlencoded\r\n", c.addr);
    assert_eq!(http_with(&c, "POST", "/api/command", &form_ct, cmd).0, 415);
    // The console's own page: same origin, by address or as localhost.
    let own = format!("Host: {}\r\nOrigin: http://{}\r\n{json_ct}", c.addr, c.addr);
    assert_eq!(http_with(&c, "POST", "/api/command", &own, cmd).0, 409, "reaches the handler (no run going)");
    assert_eq!(http_with(&c, "GET", "/api/info", &format!("Host: localhost:{port}\r\n"), None).0, 200);
    let info = json_of(&http(&c, "GET", "/api/info", None).1);
    assert_eq!(info["commands_refused_here"], 7, "{info}");
}

/// The run files go into a private folder (0700, this user's), never
/// through a link planted in it or in its place.
#[test]
fn the_data_folder_is_private_and_no_link_is_followed() {
    use std::os::unix::fs::PermissionsExt;
    let base = std::env::temp_dir().join(format!("epw-console-priv-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(&base).unwrap();
    let _cleanup = TempDir(base.clone());
    // A link where the folder should be: refused, with the reason.
    let target = base.join("elsewhere");
    std::fs::create_dir(&target).unwrap();
    let link = base.join("data");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_epw")).args(["console", "--ui", "127.0.0.1:0", "--data-dir"]).arg(&link).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a directory of this user's"), "{}", String::from_utf8_lossy(&out.stderr));
    // A fresh folder: created 0700; a run file over a planted link replaces
    // the link, and the link's target is untouched.
    let dir = base.join("fresh");
    let victim = base.join("victim.txt");
    std::fs::write(&victim, "keep").unwrap();
    epw_console::private_dir(&dir).unwrap();
    assert_eq!(std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777, 0o700);
    let file = dir.join("run-1.csv");
    std::os::unix::fs::symlink(&victim, &file).unwrap();
    let mut f = epw_console::create_private_file(&file).unwrap();
    f.write_all(b"t_s\n").unwrap();
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep", "the link's target is untouched");
    assert!(!std::fs::symlink_metadata(&file).unwrap().file_type().is_symlink());
    assert_eq!(std::fs::metadata(&file).unwrap().permissions().mode() & 0o777, 0o600);
}
