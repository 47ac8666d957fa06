//! Scenario files (`config/scenarios/*.toml`): the chair, the ground, a
//! joystick timeline and disturbances; parsed, checked key by key, and
//! refused with the key and the reason. The `[shaping]` and `[clf]`
//! sections belong to the controller and `[[fault]]` to the plant emulator:
//! they are kept as TOML here and checked by whoever uses them.

use crate::joystick::JoystickPosition;
use crate::{Ground, Params};
use serde::Deserialize;
use std::fmt;
use std::path::PathBuf;

/// A scenario or configuration file that could not be used.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The file, when there is one.
    pub file: Option<PathBuf>,
    /// The key (dotted path, `joystick[2].position`), empty for syntax errors.
    pub key: String,
    /// Why.
    pub reason: String,
}

impl From<crate::check::KeyError> for ScenarioError {
    /// A section's refused key, in no file yet (the loader names the file).
    fn from(e: crate::check::KeyError) -> ScenarioError {
        ScenarioError { file: None, key: e.key, reason: e.reason }
    }
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{}: ", file.display())?;
        }
        if !self.key.is_empty() {
            write!(f, "`{}`: ", self.key)?;
        }
        write!(f, "{}", self.reason)
    }
}

impl std::error::Error for ScenarioError {}

/// Which wheel and its gearmotor: the one wheel type of the code above the
/// bus (`[R, L]` arrays are indexed by [`Motor::index`]; the bus contract's
/// own `can_proto::Side` is converted at the codec's edge, since can-proto
/// depends on nothing of ours). Read from `"R"`/`"L"` (or `"r"`, `"right"`,
/// `"l"`, `"left"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Motor {
    /// The right gearmotor.
    #[serde(alias = "r", alias = "right")]
    R,
    /// The left gearmotor.
    #[serde(alias = "l", alias = "left")]
    L,
}

impl Motor {
    /// Its index in `[R, L]` arrays.
    pub fn index(self) -> usize {
        match self {
            Motor::R => crate::R,
            Motor::L => crate::L,
        }
    }

    /// Parses `R`, `L`, `right`, `left` (any case).
    pub fn parse(s: &str) -> Option<Motor> {
        match s.to_ascii_lowercase().as_str() {
            "r" | "right" => Some(Motor::R),
            "l" | "left" => Some(Motor::L),
            _ => None,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: Option<String>,
    description: Option<String>,
    duration_s: f64,
    #[serde(default = "default_rate")]
    control_rate_hz: f64,
    #[serde(default = "default_substeps")]
    substeps: i64,
    #[serde(default)]
    params: Params,
    #[serde(default)]
    plant: toml::Table,
    #[serde(default)]
    ground: GroundFile,
    #[serde(default)]
    shaping: toml::Table,
    #[serde(default)]
    clf: toml::Table,
    /// `[input]`: the alternative input that drives (the simulator's).
    #[serde(default)]
    input: toml::Table,
    /// `[seat]`: the seat module (the simulator's).
    #[serde(default)]
    seat: toml::Table,
    #[serde(default)]
    joystick: Vec<JoystickFile>,
    #[serde(default)]
    fault: Vec<toml::Table>,
    #[serde(default)]
    disturbance: Vec<DisturbanceFile>,
    #[serde(default)]
    tremor: Vec<TremorFile>,
    /// A sampled stick (CSV `t_s,x,y`), relative to the scenario's file.
    joystick_trace: Option<String>,
    /// `replace` (the trace is the stick) or `add` (on top of the timeline).
    joystick_trace_mode: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TremorFile {
    amplitude: f64,
    frequency_hz: f64,
    #[serde(default = "both_axes")]
    axis: String,
    #[serde(default)]
    start_s: f64,
    duration_s: Option<f64>,
}

fn both_axes() -> String {
    "both".into()
}

fn default_rate() -> f64 {
    1000.0
}
fn default_substeps() -> i64 {
    4
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct GroundFile {
    #[serde(default)]
    slope_deg: f64,
    #[serde(default)]
    uphill_direction_deg: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct JoystickFile {
    t_s: f64,
    position: Option<String>,
    x: Option<f64>,
    y: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DisturbanceFile {
    motor: String,
    torque_nm: f64,
    start_s: f64,
    duration_s: f64,
}

/// A synthetic tremor on top of the stick: `amplitude·sin(2π f (t − start))`
/// on the axes named, while it lasts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tremor {
    /// Deflection amplitude, of full scale.
    pub amplitude: f64,
    /// Frequency, Hz.
    pub frequency_hz: f64,
    /// On x (side), y (forward).
    pub on_x: bool,
    /// On y.
    pub on_y: bool,
    /// Start, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
}

/// How a sampled stick trace combines with the timeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TraceMode {
    /// The trace is the stick (a recording).
    #[default]
    Replace,
    /// The trace is added to the timeline's position (a tremor on a drive).
    Add,
}

/// A joystick move at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JoystickEvent {
    /// When, s from the start.
    pub t_s: f64,
    /// Where the stick goes.
    pub position: JoystickPosition,
    /// Its name, if it was given by name (`N`, `NE`, …).
    pub label: Option<&'static str>,
}

/// A load torque on one motor for a while.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Which motor.
    pub motor: Motor,
    /// Torque, N·m, positive opposing forward rotation.
    pub torque_nm: f64,
    /// Start, s.
    pub start_s: f64,
    /// Duration, s.
    pub duration_s: f64,
}

impl Disturbance {
    /// The end time, s.
    pub fn end_s(&self) -> f64 {
        self.start_s + self.duration_s
    }
    /// Whether it acts at `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.end_s()
    }
}

/// A checked scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Its name.
    pub name: String,
    /// What it shows.
    pub description: String,
    /// Run length, s.
    pub duration_s: f64,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// RK4 sub-steps per control period.
    pub substeps: u32,
    /// The wheelchair as the controller believes it (`[params]`).
    pub params: Params,
    /// The wheelchair as it is (the world the emulator moves): `[params]`
    /// with the Table 1 keys of `[plant]` over it.
    pub world: Params,
    /// The ground.
    pub ground: Ground,
    /// Joystick timeline, ascending in time.
    pub joystick: Vec<JoystickEvent>,
    /// Disturbances.
    pub disturbances: Vec<Disturbance>,
    /// Synthetic tremors on top of the stick.
    pub tremors: Vec<Tremor>,
    /// A sampled stick `(t_s, x, y)`, ascending in time, interpolated
    /// linearly (held after its last sample).
    pub joystick_trace: Vec<[f64; 3]>,
    /// How the trace combines with the timeline.
    pub joystick_trace_mode: TraceMode,
}

/// The summed load torques `[R, L]` (N·m) of the disturbances acting at
/// `t_s`: the one evaluation of a disturbance timeline (the scenario's, the
/// emulator's runtime ones, the console's).
pub fn disturbance_sum<'a>(disturbances: impl IntoIterator<Item = &'a Disturbance>, t_s: f64) -> [f64; 2] {
    let mut d = [0.0; 2];
    for x in disturbances {
        if x.active(t_s) {
            d[x.motor.index()] += x.torque_nm;
        }
    }
    d
}

impl Scenario {
    /// The control period, s.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.control_rate_hz
    }

    /// The joystick at `t_s`: the newest event at or before it (centre
    /// before the first). `cursor` carries the search forward between calls
    /// of a run whose time only increases (start it at 0).
    pub fn joystick_at(&self, cursor: &mut usize, t_s: f64) -> JoystickPosition {
        while *cursor < self.joystick.len() && self.joystick[*cursor].t_s <= t_s + 1e-12 {
            *cursor += 1;
        }
        let timeline = if *cursor == 0 { JoystickPosition::CENTRE } else { self.joystick[*cursor - 1].position };
        if self.tremors.is_empty() && self.joystick_trace.is_empty() {
            return timeline;
        }
        let mut p = match (self.joystick_trace.is_empty(), self.joystick_trace_mode) {
            (true, _) => timeline,
            (false, mode) => {
                let tr = &self.joystick_trace;
                let i = tr.partition_point(|s| s[0] <= t_s);
                let (x, y) = if i == 0 {
                    (tr[0][1], tr[0][2])
                } else if i == tr.len() {
                    (tr[i - 1][1], tr[i - 1][2])
                } else {
                    let (a, b) = (tr[i - 1], tr[i]);
                    let f = (t_s - a[0]) / (b[0] - a[0]);
                    (a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]))
                };
                match mode {
                    TraceMode::Replace => JoystickPosition { x, y },
                    TraceMode::Add => JoystickPosition { x: timeline.x + x, y: timeline.y + y },
                }
            }
        };
        for tr in &self.tremors {
            if t_s >= tr.start_s && t_s < tr.end_s {
                let d = tr.amplitude * (std::f64::consts::TAU * tr.frequency_hz * (t_s - tr.start_s)).sin();
                if tr.on_x {
                    p.x += d;
                }
                if tr.on_y {
                    p.y += d;
                }
            }
        }
        JoystickPosition { x: p.x.clamp(-1.0, 1.0), y: p.y.clamp(-1.0, 1.0) }
    }

    /// The scenario's disturbance torques `[R, L]` at `t_s`, N·m.
    pub fn disturbance_at(&self, t_s: f64) -> [f64; 2] {
        disturbance_sum(&self.disturbances, t_s)
    }

    /// Parses and checks scenario text (a `joystick_trace` relative to the
    /// working directory).
    pub fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse_in(text, None)
    }

    /// Parses and checks scenario text whose `joystick_trace` is relative
    /// to `dir` (the scenario file's directory). A file with sections for
    /// the controller or the emulator is refused here, naming the section:
    /// those are read by the simulator's scenario (`epw_plant::Scenario`),
    /// which this crate cannot check, and dropping them would lose them.
    pub fn parse_in(text: &str, dir: Option<&std::path::Path>) -> Result<Scenario, ScenarioError> {
        let (scenario, sections) = Scenario::parse_parts(text, dir)?;
        match sections.first_present() {
            None => Ok(scenario),
            Some(key) => Err(err(key, "read by the simulator's scenario (epw_plant::Scenario), not the model's")),
        }
    }

    /// Parses and checks the model's part of scenario text and hands back
    /// the sections other crates check (the simulator's scenario loader
    /// turns each into its typed value at once).
    pub fn parse_parts(text: &str, dir: Option<&std::path::Path>) -> Result<(Scenario, Sections), ScenarioError> {
        let raw: ScenarioFile = parse_toml(text)?;
        raw.check(dir)
    }
}

/// The sections of a scenario file that belong to other crates, as the
/// file gave them, for the one step that parses them into their types:
/// the emulator's `[plant]` keys (the Table 1 keys already taken into
/// [`Scenario::world`]), the controller's `[shaping]` and `[clf]`, and the
/// `[[fault]]` entries. No checked scenario holds these.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sections {
    /// The `[plant]` keys that are not Table 1's.
    pub plant: toml::Table,
    /// `[shaping]`.
    pub shaping: toml::Table,
    /// `[clf]`.
    pub clf: toml::Table,
    /// `[[fault]]`.
    pub faults: Vec<toml::Table>,
    /// `[input]`.
    pub input: toml::Table,
    /// `[seat]`.
    pub seat: toml::Table,
}

impl Sections {
    /// The first section that has anything in it, by its key.
    pub fn first_present(&self) -> Option<&'static str> {
        [
            ("plant", self.plant.is_empty()),
            ("shaping", self.shaping.is_empty()),
            ("clf", self.clf.is_empty()),
            ("fault", self.faults.is_empty()),
            ("input", self.input.is_empty()),
            ("seat", self.seat.is_empty()),
        ]
        .into_iter()
        .find(|(_, empty)| !empty)
        .map(|(k, _)| k)
    }
}

/// Parses TOML into `T`, naming the key of any failure.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, ScenarioError> {
    let value: toml::Value = toml::from_str(text).map_err(|e| ScenarioError {
        file: None,
        key: String::new(),
        reason: format!("not valid TOML: {}", e.to_string().trim()),
    })?;
    from_value(value, "")
}

/// Deserialises a TOML value into `T`; keys in errors are prefixed with
/// `prefix` (a section name such as `shaping`, or empty).
pub fn from_value<T: serde::de::DeserializeOwned>(value: toml::Value, prefix: &str) -> Result<T, ScenarioError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let mut key = e.path().to_string();
        let reason = e.inner().to_string();
        // Name the unknown key itself, not only the table holding it.
        if let Some(rest) = reason.strip_prefix("unknown field `")
            && let Some(end) = rest.find('`')
        {
            let field = &rest[..end];
            if key == "." || key.is_empty() {
                key = field.to_string();
            } else if !key.ends_with(field) {
                key = format!("{key}.{field}");
            }
        }
        if key == "." {
            key.clear();
        }
        if !prefix.is_empty() {
            key = if key.is_empty() { prefix.to_string() } else { format!("{prefix}.{key}") };
        }
        ScenarioError { file: None, key, reason }
    })
}

/// Splits a `[plant]` table: its Table 1 keys over `belief` give the world's
/// parameters (checked, errors name `plant.<key>`); the rest is returned
/// for the emulator.
pub fn world_params(belief: &Params, plant: &toml::Table) -> Result<(Params, toml::Table), ScenarioError> {
    let Ok(toml::Value::Table(mut table)) = toml::Value::try_from(belief) else {
        return Err(err("plant", "the parameters do not serialise"));
    };
    let mut rest = toml::Table::new();
    for (k, v) in plant {
        if table.contains_key(k) {
            table.insert(k.clone(), v.clone());
        } else {
            rest.insert(k.clone(), v.clone());
        }
    }
    let world: Params = from_value(toml::Value::Table(table), "plant")?;
    world.validate().map_err(|e| e.within("plant"))?;
    Ok((world, rest))
}

fn err(key: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    ScenarioError { file: None, key: key.into(), reason: reason.into() }
}

impl ScenarioFile {
    /// Checks the file in the order a reader meets its keys: the run, the
    /// chair and its world, the ground, the stick's timeline, the
    /// disturbances, the tremors, the sampled stick.
    fn check(self, dir: Option<&std::path::Path>) -> Result<(Scenario, Sections), ScenarioError> {
        let d = self.duration_s;
        if !(d.is_finite() && d > 0.0 && d <= 3600.0) {
            return Err(err("duration_s", format!("must be in (0, 3600] s (got {d})")));
        }
        let rate = self.control_rate_hz;
        if !(rate.is_finite() && (100.0..=2000.0).contains(&rate)) {
            return Err(err("control_rate_hz", format!("must be in [100, 2000] Hz (got {rate})")));
        }
        if !(1..=100).contains(&self.substeps) {
            return Err(err("substeps", format!("must be in [1, 100] (got {})", self.substeps)));
        }
        self.params.validate().map_err(|e| e.within("params"))?;
        let (world, plant) = world_params(&self.params, &self.plant)?;
        let ground = self.ground()?;
        let joystick = self.joystick_events(d)?;
        let disturbances = self.disturbances(d)?;
        let tremors = self.tremors(d)?;
        let (joystick_trace, joystick_trace_mode) = self.stick_trace(dir)?;
        let scenario = Scenario {
            name: self.name.unwrap_or_else(|| "unnamed".into()),
            description: self.description.unwrap_or_default(),
            duration_s: d,
            control_rate_hz: rate,
            substeps: self.substeps as u32,
            params: self.params,
            world,
            ground,
            joystick,
            disturbances,
            tremors,
            joystick_trace,
            joystick_trace_mode,
        };
        Ok((scenario, Sections { plant, shaping: self.shaping, clf: self.clf, faults: self.fault, input: self.input, seat: self.seat }))
    }

    /// The ground: a slope strictly inside ±90°, a finite uphill direction.
    fn ground(&self) -> Result<Ground, ScenarioError> {
        let s = self.ground.slope_deg;
        if !(s.is_finite() && s.abs() < 90.0) {
            return Err(err("ground.slope_deg", format!("must be strictly between -90 and 90 degrees (got {s})")));
        }
        let a = self.ground.uphill_direction_deg;
        if !a.is_finite() {
            return Err(err("ground.uphill_direction_deg", format!("must be a finite angle in degrees (got {a})")));
        }
        Ok(Ground::from_degrees(s, a))
    }

    /// The joystick timeline: each event within the run, later than the
    /// one before, a named position or both x and y in [-1, 1].
    fn joystick_events(&self, d: f64) -> Result<Vec<JoystickEvent>, ScenarioError> {
        let mut joystick = Vec::with_capacity(self.joystick.len());
        let mut last_t = f64::NEG_INFINITY;
        for (n, j) in self.joystick.iter().enumerate() {
            let key = |f: &str| format!("joystick[{n}].{f}");
            if !(j.t_s.is_finite() && j.t_s >= 0.0 && j.t_s < d) {
                return Err(err(key("t_s"), format!("must be within the run, [0, {d}) s (got {})", j.t_s)));
            }
            if j.t_s <= last_t {
                return Err(err(key("t_s"), format!("must be later than the previous event at {last_t} s (got {})", j.t_s)));
            }
            last_t = j.t_s;
            let (position, label) = match (&j.position, j.x, j.y) {
                (Some(name), None, None) => {
                    let p = JoystickPosition::named(name).ok_or_else(|| {
                        err(key("position"), format!("unknown joystick position {name:?}; known: {}", JoystickPosition::NAMES.join(", ")))
                    })?;
                    let label = JoystickPosition::NAMES.iter().find(|k| k.eq_ignore_ascii_case(name)).copied();
                    (p, label.or(Some("C")))
                }
                (None, Some(x), Some(y)) => {
                    for (f, v) in [("x", x), ("y", y)] {
                        if !(v.is_finite() && (-1.0..=1.0).contains(&v)) {
                            return Err(err(key(f), format!("must be in [-1, 1] (got {v})")));
                        }
                    }
                    (JoystickPosition { x, y }, None)
                }
                _ => return Err(err(key("position"), "give either `position` (a name) or both `x` and `y`")),
            };
            joystick.push(JoystickEvent { t_s: j.t_s, position, label });
        }
        Ok(joystick)
    }

    /// The load torques: each on a named motor, within ±200 N·m, inside
    /// the run.
    fn disturbances(&self, d: f64) -> Result<Vec<Disturbance>, ScenarioError> {
        let mut disturbances = Vec::with_capacity(self.disturbance.len());
        for (n, x) in self.disturbance.iter().enumerate() {
            let key = |f: &str| format!("disturbance[{n}].{f}");
            let motor = Motor::parse(&x.motor).ok_or_else(|| err(key("motor"), format!("must be \"R\" or \"L\" (got {:?})", x.motor)))?;
            if !(x.torque_nm.is_finite() && x.torque_nm.abs() <= 200.0) {
                return Err(err(key("torque_nm"), format!("must be within ±200 N·m (got {})", x.torque_nm)));
            }
            if !(x.start_s.is_finite() && x.start_s >= 0.0 && x.start_s < d) {
                return Err(err(key("start_s"), format!("must be within the run, [0, {d}) s (got {})", x.start_s)));
            }
            if !(x.duration_s.is_finite() && x.duration_s > 0.0 && x.start_s + x.duration_s <= d + 1e-9) {
                return Err(err(
                    key("duration_s"),
                    format!("must be positive and end within the run at {d} s (got {} from {} s)", x.duration_s, x.start_s),
                ));
            }
            disturbances.push(Disturbance { motor, torque_nm: x.torque_nm, start_s: x.start_s, duration_s: x.duration_s });
        }
        Ok(disturbances)
    }

    /// The synthetic tremors on the stick.
    fn tremors(&self, d: f64) -> Result<Vec<Tremor>, ScenarioError> {
        let mut tremors = Vec::with_capacity(self.tremor.len());
        for (n, t) in self.tremor.iter().enumerate() {
            let key = |f: &str| format!("tremor[{n}].{f}");
            if !(t.amplitude.is_finite() && (0.0..=1.0).contains(&t.amplitude)) {
                return Err(err(key("amplitude"), format!("must be in [0, 1] (got {})", t.amplitude)));
            }
            if !(t.frequency_hz.is_finite() && (0.1..=50.0).contains(&t.frequency_hz)) {
                return Err(err(key("frequency_hz"), format!("must be in [0.1, 50] Hz (got {})", t.frequency_hz)));
            }
            let (on_x, on_y) = match t.axis.to_ascii_lowercase().as_str() {
                "x" => (true, false),
                "y" => (false, true),
                "both" => (true, true),
                other => return Err(err(key("axis"), format!("must be \"x\", \"y\" or \"both\" (got {other:?})"))),
            };
            if !(t.start_s.is_finite() && t.start_s >= 0.0 && t.start_s < d) {
                return Err(err(key("start_s"), format!("must be within the run, [0, {d}) s (got {})", t.start_s)));
            }
            let end_s = match t.duration_s {
                None => d,
                Some(x) if x.is_finite() && x > 0.0 => t.start_s + x,
                Some(x) => return Err(err(key("duration_s"), format!("must be positive (got {x})"))),
            };
            tremors.push(Tremor { amplitude: t.amplitude, frequency_hz: t.frequency_hz, on_x, on_y, start_s: t.start_s, end_s });
        }
        Ok(tremors)
    }

    /// The sampled stick (read relative to `dir`) and how it combines
    /// with the timeline.
    fn stick_trace(&self, dir: Option<&std::path::Path>) -> Result<(Vec<[f64; 3]>, TraceMode), ScenarioError> {
        let joystick_trace_mode = match self.joystick_trace_mode.as_deref() {
            None | Some("replace") => TraceMode::Replace,
            Some("add") => TraceMode::Add,
            Some(other) => return Err(err("joystick_trace_mode", format!("must be \"replace\" or \"add\" (got {other:?})"))),
        };
        let joystick_trace = match &self.joystick_trace {
            None => Vec::new(),
            Some(f) => {
                let path = dir.map(|d| d.join(f)).unwrap_or_else(|| std::path::PathBuf::from(f));
                let text =
                    std::fs::read_to_string(&path).map_err(|e| err("joystick_trace", format!("cannot read {}: {e}", path.display())))?;
                read_stick_trace(&text).map_err(|why| err("joystick_trace", format!("{}: {why}", path.display())))?
            }
        };
        Ok((joystick_trace, joystick_trace_mode))
    }
}

/// Reads a stick trace: CSV lines `t_s,x,y` (a header line allowed, `#`
/// comments and blank lines skipped), times strictly ascending and
/// non-negative, deflections in [-1, 1]. Errors name the line.
pub fn read_stick_trace(text: &str) -> Result<Vec<[f64; 3]>, String> {
    let mut out: Vec<[f64; 3]> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != 3 {
            return Err(format!("line {}: expected t_s,x,y (got {line:?})", n + 1));
        }
        let parsed: Result<Vec<f64>, _> = cells.iter().map(|c| c.parse::<f64>()).collect();
        let Ok(v) = parsed else {
            if out.is_empty() && n == 0 {
                continue; // the header
            }
            return Err(format!("line {}: not numbers: {line:?}", n + 1));
        };
        let (t, x, y) = (v[0], v[1], v[2]);
        if !(t.is_finite() && t >= 0.0) {
            return Err(format!("line {}: t_s must be finite and ≥ 0 (got {t})", n + 1));
        }
        if let Some(last) = out.last()
            && t <= last[0]
        {
            return Err(format!("line {}: t_s must be later than the previous sample's {} (got {t})", n + 1, last[0]));
        }
        for (name, a) in [("x", x), ("y", y)] {
            if !(a.is_finite() && (-1.0..=1.0).contains(&a)) {
                return Err(format!("line {}: {name} must be in [-1, 1] (got {a})", n + 1));
            }
        }
        out.push([t, x, y]);
    }
    if out.is_empty() {
        return Err("no samples".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"
duration_s = 5.0
[ground]
slope_deg = 4.0
[[joystick]]
t_s = 0.5
position = "N"
[[joystick]]
t_s = 2.0
x = 0.5
y = 0.5
[[disturbance]]
motor = "R"
torque_nm = 2.0
start_s = 3.0
duration_s = 1.0
"#;

    /// Issue 15: a synthetic tremor rides on the timeline; a sampled stick
    /// replaces it or adds to it; bad traces are refused with the line.
    #[test]
    fn tremors_and_stick_traces_drive_the_stick() {
        let s = Scenario::parse(&format!(
            "{OK}[[tremor]]\namplitude = 0.2\nfrequency_hz = 5.0\naxis = \"x\"\nstart_s = 1.0\nduration_s = 0.5\n"
        ))
        .unwrap();
        let mut c = 0;
        let at = |t: f64| s.joystick_at(&mut 0, t);
        assert_eq!(s.joystick_at(&mut c, 0.9), JoystickPosition::named("N").unwrap(), "before the tremor");
        let p = at(1.05); // a quarter period in: +0.2 on x
        assert!((p.x - 0.2).abs() < 1e-9 && (p.y - 1.0).abs() < 1e-12, "{p:?}");
        assert_eq!(at(1.6), JoystickPosition::named("N").unwrap(), "after it");
        let e = Scenario::parse(&format!("{OK}[[tremor]]\namplitude = 2.0\nfrequency_hz = 5.0\n")).unwrap_err();
        assert_eq!(e.key, "tremor[0].amplitude");

        let dir = std::env::temp_dir().join(format!("epw-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("stick.csv"), "t_s,x,y\n0.0,0.0,0.0\n1.0,0.0,1.0\n2.0,0.5,1.0\n").unwrap();
        let s = Scenario::parse_in(&format!("joystick_trace = \"stick.csv\"\n{OK}"), Some(&dir)).unwrap();
        let p = s.joystick_at(&mut 0, 0.5);
        assert!((p.y - 0.5).abs() < 1e-12 && p.x == 0.0, "interpolated: {p:?}");
        assert_eq!(s.joystick_at(&mut 0, 4.0), JoystickPosition { x: 0.5, y: 1.0 }, "held after the last sample");
        let s = Scenario::parse_in(&format!("joystick_trace = \"stick.csv\"\njoystick_trace_mode = \"add\"\n{OK}"), Some(&dir)).unwrap();
        assert_eq!(s.joystick_at(&mut 0, 2.5), JoystickPosition { x: 1.0, y: 1.0 }, "added to the timeline's (0.5, 0.5), clamped");
        for (bad, why) in [
            ("0.0,0,0\n0.0,0,0\n", "line 2: t_s must be later"),
            ("0.0,0,1.5\n", "line 1: y must be in"),
            ("0.0,0\n", "line 1: expected t_s,x,y"),
            ("t,x,y\n", "no samples"),
            ("0,0,0\nx,y,z\n", "line 2: not numbers"),
        ] {
            let e = read_stick_trace(bad).unwrap_err();
            assert!(e.contains(why), "{bad:?}: {e}");
        }
        let e = Scenario::parse_in(&format!("joystick_trace = \"missing.csv\"\n{OK}"), Some(&dir)).unwrap_err();
        assert!(e.key == "joystick_trace" && e.reason.contains("cannot read"), "{e:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn parses_a_good_file() {
        let s = Scenario::parse(OK).unwrap();
        assert_eq!(s.joystick.len(), 2);
        assert_eq!(s.joystick[0].label, Some("N"));
        assert_eq!(s.disturbances[0].motor, Motor::R);
        assert_eq!(s.params, Params::TABLE_1);
        assert!((s.ground.slope_rad.to_degrees() - 4.0).abs() < 1e-12);
    }

    fn refused(text: &str) -> ScenarioError {
        Scenario::parse(text).unwrap_err()
    }

    #[test]
    fn bad_inputs_name_key_and_reason() {
        let e = refused(&OK.replace("[ground]", "[ground]\nbogus = 1"));
        assert_eq!(e.key, "ground.bogus", "{e}");
        assert!(e.reason.contains("unknown field"));
        let e = refused(&OK.replace("duration_s = 5.0", "duration_s = 5.0\n[params]\nmass_kg = -3.0"));
        assert_eq!(e.key, "params.mass_kg", "{e}");
        assert!(e.reason.contains("-3"));
        let e = refused(&OK.replace("slope_deg = 4.0", "slope_deg = 90.0"));
        assert_eq!(e.key, "ground.slope_deg");
        let e = refused(&OK.replace("\"N\"", "\"NNE\""));
        assert_eq!(e.key, "joystick[0].position");
        assert!(e.reason.contains("NNE"));
        let e = refused(&OK.replace("start_s = 3.0", "start_s = 4.5"));
        assert_eq!(e.key, "disturbance[0].duration_s", "{e}");
        let e = refused(&OK.replace("torque_nm = 2.0", "torque_nm = \"two\""));
        assert_eq!(e.key, "disturbance[0].torque_nm", "{e}");
        assert!(e.reason.contains("invalid type"), "{e}");
        let e = refused("duration_s = ");
        assert!(e.reason.contains("not valid TOML"), "{e}");
        let e = refused(&OK.replace("t_s = 2.0", "t_s = 0.2"));
        assert_eq!(e.key, "joystick[1].t_s");
    }
}
