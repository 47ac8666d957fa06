//! The simulator console: the paper's GUI as a local web page.
//!
//! - `epw console --ui ADDR`: simulation only. Simulate runs the engine
//!   `epwd` gives ([`session::SimEngine`]: the daemon's scan cycle against
//!   this crate's emulator, what `epw simulate` runs) paced at 1–10× real
//!   time; the page's joystick, slope, disturbances, faults and reset button
//!   reach it through a lock-free request queue.
//! - `epw-plant run --interface vcan0 --ui ADDR`: live. The page drives the
//!   emulated world while the real `epwd` controls it; its commands go into
//!   the very mailbox the Unix control socket uses, and rows come out of a
//!   bounded queue the real-time loop fills without ever blocking.
//!
//! HTTP (axum) serves the page and a small JSON API; one WebSocket per page
//! carries the decimated plot data and the status strip. The page's files
//! and uPlot (from npm, vendored under `ui/vendor/`) are compiled into the
//! binary: nothing is fetched at run time.

pub mod form;
pub mod live;
pub mod session;

use axum::Router;
use axum::body::Body;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Json, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use epw_plant::PlantCommand;
use form::{Form, PARAM_FIELDS, SPEEDS};
use serde_json::{Value, json};
use session::SimRun;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::broadcast;

/// The page, its script and style, and uPlot.
pub mod assets {
    /// `ui/index.html`.
    pub const INDEX_HTML: &str = include_str!("../ui/index.html");
    /// `ui/app.js`.
    pub const APP_JS: &str = include_str!("../ui/app.js");
    /// `ui/app.css`.
    pub const APP_CSS: &str = include_str!("../ui/app.css");
    /// uPlot's minified script (npm `uplot`, see `ui/package.json`).
    pub const UPLOT_JS: &str = include_str!("../ui/vendor/uPlot.iife.min.js");
    /// uPlot's style sheet.
    pub const UPLOT_CSS: &str = include_str!("../ui/vendor/uPlot.min.css");
}

const FAVICON_SVG: &str = "<svg xmlns='http://www.w3.org/2000/svg' viewBox='0 0 16 16'><circle cx='8' cy='8' r='7' fill='#1f7a3a'/></svg>";

/// Where the console gets its world from.
pub enum Mode {
    /// The lockstep simulation, started from the page, stepped by the
    /// engines this makes (`epw console`: the daemon's scan cycle against
    /// the emulator).
    Sim(session::EngineFactory),
    /// The live emulator on a CAN bus.
    Live(live::LiveLink),
}

/// The console's shared state (never touched by a paced thread).
pub struct Console {
    mode: Mode,
    tx: broadcast::Sender<Arc<str>>,
    run: Mutex<Option<SimRun>>,
    next_id: AtomicU64,
    data_dir: PathBuf,
    last_status: Mutex<Option<Arc<str>>>,
    /// Page commands refused before reaching the plant.
    refused_here: AtomicU64,
}

type Shared = Arc<Console>;

impl Console {
    /// A console writing its run files into `data_dir` and sending the
    /// pages' messages on `tx` (from [`channel`]; the live pump sends on it
    /// too).
    pub fn new(mode: Mode, data_dir: PathBuf, tx: broadcast::Sender<Arc<str>>) -> std::io::Result<Shared> {
        private_dir(&data_dir)?;
        Ok(Arc::new(Console {
            mode,
            tx,
            run: Mutex::new(None),
            next_id: AtomicU64::new(1),
            data_dir,
            last_status: Mutex::new(None),
            refused_here: AtomicU64::new(0),
        }))
    }

    fn mode_name(&self) -> &'static str {
        match self.mode {
            Mode::Sim(_) => "sim",
            Mode::Live(_) => "live",
        }
    }

    /// Stops a simulation run, if one is going.
    pub fn stop_run(&self) {
        if let Ok(r) = self.run.lock()
            && let Some(r) = r.as_ref()
        {
            r.stop.store(true, Ordering::Release);
        }
    }
}

/// Makes `dir` the console's private folder: created with mode 0700 if it
/// is not there; if it is, it must be a directory of this user's (not a
/// link), and it is set to 0700. Run files go in it with
/// [`create_private_file`].
pub fn private_dir(dir: &std::path::Path) -> std::io::Result<()> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::DirBuilder::new().mode(0o700).create(dir)
        }
        Err(e) => Err(e),
        Ok(m) => {
            // SAFETY: geteuid has no preconditions.
            let me = unsafe { libc::geteuid() };
            if !m.is_dir() || m.uid() != me {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::PermissionDenied,
                    format!(
                        "{} is not a directory of this user's (a link, a file, or another user's): refused as the console's data folder",
                        dir.display()
                    ),
                ));
            }
            std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
        }
    }
}

/// Creates a run file afresh, mode 0600, never through a link: whatever
/// stands at `path` (a file of an earlier session, or a link planted there)
/// is removed first (a link, not its target), and the file is created with
/// `O_EXCL`, which refuses a link planted in between.
pub fn create_private_file(path: &std::path::Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    match std::fs::remove_file(path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    std::fs::OpenOptions::new().write(true).create_new(true).mode(0o600).open(path)
}

/// Whether a request's Host is this console: an IP address (with its port)
/// or `localhost`. A name other than localhost means the page was reached
/// through DNS, which is how DNS rebinding lets another site's script read
/// the console's answers: refused.
pub fn host_allowed(host: &str) -> bool {
    let name = if let Some(rest) = host.strip_prefix('[') {
        // [v6]:port
        return rest.split_once(']').is_some_and(|(ip, port)| ip.parse::<std::net::Ipv6Addr>().is_ok() && port_ok(port));
    } else {
        match host.rsplit_once(':') {
            Some((n, port)) if port_ok(&format!(":{port}")) => n,
            _ => host,
        }
    };
    name.eq_ignore_ascii_case("localhost") || name.parse::<std::net::Ipv4Addr>().is_ok()
}

fn port_ok(p: &str) -> bool {
    p.is_empty() || p.strip_prefix(':').is_some_and(|d| d.parse::<u16>().is_ok())
}

/// Whether a request's Origin, if it has one, is the console itself
/// (`http://` + its Host): a page of another site sends its own origin.
pub fn origin_allowed(origin: Option<&str>, host: &str) -> bool {
    origin.is_none_or(|o| o.strip_prefix("http://").is_some_and(|h| h.eq_ignore_ascii_case(host)))
}

/// Refuses requests from other sites before any handler runs: a Host that
/// is not an address or localhost (DNS rebinding), an Origin that is not
/// the console's own (another page posting to it, or opening `/ws`).
async fn same_site(State(c): State<Shared>, req: axum::extract::Request, next: axum::middleware::Next) -> Response {
    let h = req.headers();
    let host = h.get(header::HOST).and_then(|v| v.to_str().ok()).unwrap_or("");
    let origin = h.get(header::ORIGIN).map(|v| v.to_str().unwrap_or("\u{0}"));
    if !host_allowed(host) {
        c.refused_here.fetch_add(1, Ordering::Relaxed);
        return bad(
            StatusCode::MISDIRECTED_REQUEST,
            json!({"ok": false, "error": format!("Host {host:?} is not this console: use its address or localhost")}),
        );
    }
    if !origin_allowed(origin, host) {
        c.refused_here.fetch_add(1, Ordering::Relaxed);
        return bad(
            StatusCode::FORBIDDEN,
            json!({"ok": false, "error": format!("requests from another site are refused (Origin {:?})", origin.unwrap_or(""))}),
        );
    }
    next.run(req).await
}

/// A fresh folder for the console's run files: not a predictable name (a
/// link planted at `/tmp/epw-console-<pid>` would have received them); the
/// console creates it with mode 0700.
pub fn default_data_dir() -> PathBuf {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_nanos()).unwrap_or(0);
    let mut x = (u64::from(std::process::id()) << 32) ^ u64::from(nanos) ^ 0x9E37_79B9_7F4A_7C15;
    x ^= x >> 33;
    x = x.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    x ^= x >> 33;
    std::env::temp_dir().join(format!("epw-console-{}-{x:016x}", std::process::id()))
}

pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    use anyhow::Context;
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("console")
        .enable_all()
        .build()
        .context("cannot start the console's runtime")
}

/// Binds the console's listener and says where it is (stdout, one line).
pub async fn bind_console(addr: SocketAddr) -> anyhow::Result<tokio::net::TcpListener> {
    use anyhow::Context;
    use std::io::Write;
    let listener = tokio::net::TcpListener::bind(addr).await.with_context(|| format!("cannot listen on {addr}"))?;
    let local = listener.local_addr()?;
    check_bind(&local);
    println!("console: http://{local}/");
    std::io::stdout().flush()?;
    Ok(listener)
}

/// Serves the console in simulation mode on `addr` until SIGINT or
/// SIGTERM, stepping runs with the engines `engine` makes.
pub fn run_sim(addr: SocketAddr, data_dir: Option<PathBuf>, engine: session::EngineFactory) -> anyhow::Result<()> {
    use anyhow::Context;
    let data_dir = data_dir.unwrap_or_else(default_data_dir);
    let rt = runtime()?;
    rt.block_on(async move {
        let listener = bind_console(addr).await?;
        let console =
            Console::new(Mode::Sim(engine), data_dir.clone(), channel()).with_context(|| format!("cannot use {}", data_dir.display()))?;
        tracing::info!(data_dir = %data_dir.display(), "simulator console (simulation only)");
        let shutdown = async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
            }
        };
        serve(listener, console, shutdown).await.context("the console server failed")
    })
}

/// The channel the pages' messages go out on.
pub fn channel() -> broadcast::Sender<Arc<str>> {
    broadcast::channel(256).0
}

/// Warns when the address is reachable from other machines.
pub fn check_bind(addr: &SocketAddr) {
    if !addr.ip().is_loopback() {
        tracing::warn!(
            %addr,
            "the console is bound to a non-loopback address: anyone who can reach it can drive the emulated chair, and it has no login"
        );
    }
}

/// The router (tests build it on their own listener).
pub fn router(console: Shared) -> Router {
    Router::new()
        .route("/", get(|| async { page(assets::INDEX_HTML, "text/html; charset=utf-8") }))
        .route("/app.js", get(|| async { page(assets::APP_JS, "text/javascript; charset=utf-8") }))
        .route("/app.css", get(|| async { page(assets::APP_CSS, "text/css; charset=utf-8") }))
        .route("/vendor/uPlot.iife.min.js", get(|| async { page(assets::UPLOT_JS, "text/javascript; charset=utf-8") }))
        .route("/vendor/uPlot.min.css", get(|| async { page(assets::UPLOT_CSS, "text/css; charset=utf-8") }))
        .route("/favicon.ico", get(|| async { page(FAVICON_SVG, "image/svg+xml") }))
        .route("/api/info", get(info))
        .route("/api/check", post(check))
        .route("/api/simulate", post(simulate))
        .route("/api/stop", post(stop))
        .route("/api/record", post(record))
        .route("/api/command", post(command))
        .route("/api/scenario.toml", post(save_scenario))
        .route("/api/run.csv", get(run_csv))
        .route("/api/run.candump", get(run_candump))
        .route("/api/run.mcap", get(run_mcap))
        .route("/ws", get(ws))
        .layer(axum::middleware::from_fn_with_state(console.clone(), same_site))
        .with_state(console)
}

/// Serves the console on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: tokio::net::TcpListener,
    console: Shared,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    // Keep the newest status for pages that connect later.
    let mut rx = console.tx.subscribe();
    let keeper = console.clone();
    tokio::spawn(async move {
        loop {
            match rx.recv().await {
                Ok(m) if m.starts_with("{\"type\":\"status\"") => {
                    if let Ok(mut s) = keeper.last_status.lock() {
                        *s = Some(m);
                    }
                }
                Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => break,
            }
        }
    });
    let c = console.clone();
    axum::serve(listener, router(console))
        .with_graceful_shutdown(async move {
            shutdown.await;
            c.stop_run();
        })
        .await
}

fn page(body: &'static str, mime: &'static str) -> Response {
    ([(header::CONTENT_TYPE, mime), (header::CACHE_CONTROL, "no-cache")], body).into_response()
}

fn bad(status: StatusCode, v: Value) -> Response {
    (status, Json(v)).into_response()
}

async fn info(State(c): State<Shared>) -> Json<Value> {
    let positions: serde_json::Map<String, Value> = epw_model::JoystickPosition::NAMES
        .iter()
        .filter_map(|n| epw_model::JoystickPosition::named(n).map(|p| (n.to_string(), json!([p.x, p.y]))))
        .collect();
    let fields: Vec<Value> = PARAM_FIELDS.iter().map(|(k, sym, unit)| json!({"key": k, "symbol": sym, "unit": unit})).collect();
    let live = match &c.mode {
        Mode::Sim(_) => Value::Null,
        Mode::Live(l) => l.info(),
    };
    Json(json!({
        "mode": c.mode_name(),
        "defaults": Form::defaults(),
        "param_fields": fields,
        "speeds": SPEEDS,
        "controllers": epw_control::ControllerKind::ALL.map(|k| k.name()),
        "positions": positions,
        "plot_columns": session::PLOT_COLUMNS,
        "plot_rate_hz": session::PLOT_RATE_HZ,
        "shaping": form::controller_sections().0,
        "live": live,
        "commands_refused_here": c.refused_here.load(Ordering::Relaxed),
    }))
}

async fn check(Json(form): Json<Form>) -> Json<Value> {
    match form::check(&form) {
        Ok(_) => Json(json!({"ok": true, "errors": {}})),
        Err(e) => Json(json!({"ok": false, "errors": e})),
    }
}

async fn simulate(State(c): State<Shared>, Json(f): Json<Form>) -> Response {
    if !matches!(c.mode, Mode::Sim(_)) {
        return bad(
            StatusCode::CONFLICT,
            json!({"ok": false, "error": "live mode: the emulator runs all the time; Record starts a new recording"}),
        );
    }
    let checked = match form::check(&f) {
        Ok(x) => x,
        Err(e) => return bad(StatusCode::UNPROCESSABLE_ENTITY, json!({"ok": false, "errors": e})),
    };
    let Ok(mut slot) = c.run.lock() else { return bad(StatusCode::INTERNAL_SERVER_ERROR, json!({"ok": false})) };
    if let Some(r) = slot.as_ref() {
        if !r.live.done.load(Ordering::Acquire) {
            return bad(StatusCode::CONFLICT, json!({"ok": false, "error": "a run is going: press Stop first"}));
        }
        let _ = std::fs::remove_file(&r.csv_path);
    }
    let id = c.next_id.fetch_add(1, Ordering::Relaxed);
    let path = c.data_dir.join(format!("run-{id}.csv"));
    let Mode::Sim(engine) = &c.mode else {
        return bad(StatusCode::CONFLICT, json!({"ok": false, "error": "live mode: the world is the emulator on the bus"}));
    };
    match session::start_sim(id, checked, path, c.tx.clone(), engine.clone()) {
        Ok(run) => {
            *slot = Some(run);
            Json(json!({"ok": true, "run": id})).into_response()
        }
        Err(e) => bad(StatusCode::INTERNAL_SERVER_ERROR, json!({"ok": false, "error": format!("cannot start the run: {e}")})),
    }
}

async fn stop(State(c): State<Shared>) -> Response {
    match &c.mode {
        Mode::Sim(_) => {
            c.stop_run();
            Json(json!({"ok": true})).into_response()
        }
        Mode::Live(l) => {
            // Stop in live mode: centre the joystick and end the recording.
            let r = l.request(PlantCommand::Joystick { x: 0.0, y: 0.0 }).await;
            l.stop_recording();
            Json(json!({"ok": r.is_ok(), "error": r.err()})).into_response()
        }
    }
}

/// Live mode: close the recording and start a new one (the CSV and the
/// candump log start again from now).
async fn record(State(c): State<Shared>) -> Response {
    match &c.mode {
        Mode::Sim(_) => bad(StatusCode::CONFLICT, json!({"ok": false, "error": "simulation mode: Simulate starts a run"})),
        Mode::Live(l) => match l.start_recording() {
            Ok(id) => Json(json!({"ok": true, "run": id})).into_response(),
            Err(e) => bad(StatusCode::INTERNAL_SERVER_ERROR, json!({"ok": false, "error": format!("cannot start a recording: {e}")})),
        },
    }
}

async fn command(State(c): State<Shared>, headers: axum::http::HeaderMap, body: String) -> Response {
    // JSON with its content type only: a form or text/plain body is what a
    // page of another site can post without asking (a "simple" request).
    let json =
        headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).is_some_and(|v| v.trim_start().starts_with("application/json"));
    if !json {
        c.refused_here.fetch_add(1, Ordering::Relaxed);
        return bad(StatusCode::UNSUPPORTED_MEDIA_TYPE, json!({"ok": false, "error": "a command is JSON: Content-Type: application/json"}));
    }
    let cmd: PlantCommand = match serde_json::from_str(&body) {
        Ok(x) => x,
        Err(e) => {
            c.refused_here.fetch_add(1, Ordering::Relaxed);
            return bad(StatusCode::BAD_REQUEST, json!({"ok": false, "error": format!("bad command: {e}")}));
        }
    };
    // The emulator's own checks, here, before anything reaches the plant.
    if let Err(e) = cmd.check() {
        c.refused_here.fetch_add(1, Ordering::Relaxed);
        return bad(StatusCode::UNPROCESSABLE_ENTITY, json!({"ok": false, "error": e}));
    }
    let r = match &c.mode {
        Mode::Live(l) => l.request(cmd).await,
        Mode::Sim(_) => {
            let requests = match c
                .run
                .lock()
                .ok()
                .and_then(|r| r.as_ref().filter(|r| !r.live.done.load(Ordering::Acquire)).map(|r| r.requests.clone()))
            {
                Some(q) => q,
                None => return bad(StatusCode::CONFLICT, json!({"ok": false, "error": "no run is going: press Simulate first"})),
            };
            let (tx, rx) = std::sync::mpsc::sync_channel(1);
            if requests.push((cmd, tx)).is_err() {
                Err("busy: too many commands pending".to_string())
            } else {
                tokio::task::spawn_blocking(move || rx.recv_timeout(Duration::from_secs(2)))
                    .await
                    .map_err(|e| e.to_string())
                    .and_then(|r| r.map_err(|_| "no answer from the simulation".to_string()))
                    .and_then(|r| r)
            }
        }
    };
    match r {
        Ok(()) => Json(json!({"ok": true})).into_response(),
        Err(e) => bad(StatusCode::UNPROCESSABLE_ENTITY, json!({"ok": false, "error": e})),
    }
}

async fn save_scenario(State(c): State<Shared>, Json(f): Json<Form>) -> Response {
    let checked = match form::check(&f) {
        Ok(x) => x,
        Err(e) => return bad(StatusCode::UNPROCESSABLE_ENTITY, json!({"ok": false, "errors": e})),
    };
    // The last run with these parameters, length and controller: save it as
    // run (its starting slope and its timeline), so it can be repeated.
    let same = |r: &&SimRun| {
        r.checked.scenario.params == checked.scenario.params
            && r.checked.scenario.duration_s == checked.scenario.duration_s
            && r.checked.kind == checked.kind
    };
    let (checked, events) = c
        .run
        .lock()
        .ok()
        .and_then(|r| r.as_ref().filter(same).map(|r| (r.checked.clone(), r.events.lock().map(|e| e.clone()).unwrap_or_default())))
        .unwrap_or((checked, Vec::new()));
    let text = form::scenario_toml(&checked, &events);
    (
        [
            (header::CONTENT_TYPE, "application/toml; charset=utf-8"),
            (header::CONTENT_DISPOSITION, "attachment; filename=\"console-run.toml\""),
        ],
        text,
    )
        .into_response()
}

async fn file_response(path: PathBuf, name: String, mime: &'static str) -> Response {
    match tokio::fs::read(&path).await {
        Ok(bytes) => (
            [(header::CONTENT_TYPE, mime.to_string()), (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{name}\""))],
            Body::from(bytes),
        )
            .into_response(),
        Err(e) => bad(StatusCode::NOT_FOUND, json!({"ok": false, "error": format!("cannot read {}: {e}", path.display())})),
    }
}

async fn run_csv(State(c): State<Shared>) -> Response {
    let found = match &c.mode {
        Mode::Sim(_) => {
            c.run.lock().ok().and_then(|r| r.as_ref().map(|r| (r.id, r.csv_path.clone(), r.csv_complete.load(Ordering::Acquire))))
        }
        Mode::Live(l) => l.recording_csv(),
    };
    match found {
        None => bad(StatusCode::NOT_FOUND, json!({"ok": false, "error": "no run yet"})),
        Some((_, _, false)) => bad(StatusCode::CONFLICT, json!({"ok": false, "error": "the run is still going: press Stop first"})),
        Some((id, path, true)) => file_response(path, format!("epw-run-{id}.csv"), "text/csv; charset=utf-8").await,
    }
}

/// The run as MCAP (epw-mcap: /odom, /joint_states, /wheel_command, and in
/// live mode /can from the candump recording), written beside its CSV
/// once the run is complete, from the CSV's rows.
async fn run_mcap(State(c): State<Shared>) -> Response {
    // Live: candump's stamps are the wall clock's, the rows' the
    // emulator's; the offset the pump measured puts /can on the rows' time.
    let (found, candump, offset_s) = match &c.mode {
        Mode::Sim(_) => (
            c.run.lock().ok().and_then(|r| r.as_ref().map(|r| (r.id, r.csv_path.clone(), r.csv_complete.load(Ordering::Acquire)))),
            None,
            0.0,
        ),
        Mode::Live(l) => (l.recording_csv(), l.recording_candump().map(|(_, p, _)| p), l.recording_clock_offset_s().unwrap_or(0.0)),
    };
    match found {
        None => bad(StatusCode::NOT_FOUND, json!({"ok": false, "error": "no run yet"})),
        Some((_, _, false)) => bad(StatusCode::CONFLICT, json!({"ok": false, "error": "the run is still going: press Stop first"})),
        Some((id, csv, true)) => {
            let mcap = csv.with_extension("mcap");
            let out = mcap.clone();
            let made = tokio::task::spawn_blocking(move || -> anyhow::Result<()> {
                let text = std::fs::read_to_string(&csv)?;
                let rows = epw_mcap::rows_from_csv(&text)?;
                epw_mcap::write_run_aligned(&out, &rows, candump.as_deref(), offset_s)
            })
            .await;
            match made {
                Ok(Ok(())) => file_response(mcap, format!("epw-run-{id}.mcap"), "application/octet-stream").await,
                Ok(Err(e)) => {
                    bad(StatusCode::INTERNAL_SERVER_ERROR, json!({"ok": false, "error": format!("cannot write the MCAP: {e:#}")}))
                }
                Err(e) => bad(StatusCode::INTERNAL_SERVER_ERROR, json!({"ok": false, "error": format!("cannot write the MCAP: {e}")})),
            }
        }
    }
}

async fn run_candump(State(c): State<Shared>) -> Response {
    match &c.mode {
        Mode::Sim(_) => {
            bad(StatusCode::NOT_FOUND, json!({"ok": false, "error": "a simulation has no bus; the candump log is for live mode"}))
        }
        Mode::Live(l) => match l.recording_candump() {
            None => bad(StatusCode::NOT_FOUND, json!({"ok": false, "error": "no recording yet"})),
            Some((_, _, false)) => {
                bad(StatusCode::CONFLICT, json!({"ok": false, "error": "the recording is still going: press Stop first"}))
            }
            Some((id, path, true)) => file_response(path, format!("epw-run-{id}.candump.log"), "text/plain; charset=utf-8").await,
        },
    }
}

async fn ws(State(c): State<Shared>, upgrade: WebSocketUpgrade) -> Response {
    upgrade.on_upgrade(move |socket| page_socket(socket, c))
}

async fn page_socket(mut socket: WebSocket, c: Shared) {
    let mut rx = c.tx.subscribe();
    let last = c.last_status.lock().ok().and_then(|s| s.clone());
    if let Some(s) = last
        && socket.send(Message::Text(s.as_ref().into())).await.is_err()
    {
        return;
    }
    let mut lagged = 0u64;
    loop {
        tokio::select! {
            m = rx.recv() => match m {
                Ok(m) => {
                    if socket.send(Message::Text(m.as_ref().into())).await.is_err() {
                        break;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    lagged += n;
                    let note = json!({"type": "lagged", "messages": lagged}).to_string();
                    if socket.send(Message::Text(note.into())).await.is_err() {
                        break;
                    }
                }
                Err(broadcast::error::RecvError::Closed) => break,
            },
            m = socket.recv() => match m {
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => {}
            },
        }
    }
}

#[cfg(test)]
mod same_site_tests {
    use super::{host_allowed, origin_allowed};

    #[test]
    fn hosts_and_origins() {
        for ok in ["127.0.0.1:8080", "127.0.0.1", "localhost:8080", "LOCALHOST", "10.0.2.15:8080", "[::1]:8080", "[::1]"] {
            assert!(host_allowed(ok), "{ok}");
        }
        for bad in ["evil.example", "evil.example:8080", "", "127.0.0.1.evil.example", "[::1]:x", "localhost:99999", "127.0.0.1:8080:1"] {
            assert!(!host_allowed(bad), "{bad}");
        }
        assert!(origin_allowed(None, "127.0.0.1:8080"));
        assert!(origin_allowed(Some("http://127.0.0.1:8080"), "127.0.0.1:8080"));
        assert!(!origin_allowed(Some("http://evil.example"), "127.0.0.1:8080"));
        assert!(!origin_allowed(Some("null"), "127.0.0.1:8080"));
        assert!(!origin_allowed(Some("https://127.0.0.1:8080"), "127.0.0.1:8080"));
    }
}
