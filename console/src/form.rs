//! The console's form: the parameters panel, run length, slope, controller
//! and pace, as the page sends them (every number as the text typed), checked
//! with the very rules the scenario files are checked with
//! ([`epw_plant::scenario::Scenario::parse`]), field by field, so each bad field
//! gets its own reason in place. Also the scenario TOML the page saves.

use epw_control::ControllerKind;
use epw_model::{JoystickPosition, Params};
use epw_plant::scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Table 1's rows as the panel shows them: the key (as in a TOML file), the
/// paper's symbol and the unit.
pub const PARAM_FIELDS: [(&str, &str, &str); 19] = [
    ("la_h", "La", "H"),
    ("ra_ohm", "Ra", "Ω"),
    ("k_nm_per_a", "k", "N·m/A"),
    ("j_kg_m2", "J", "kg·m²"),
    ("b_nm_s_per_rad", "B", "N·m·s/rad"),
    ("wheel_radius_m", "r", "m"),
    ("track_width_m", "2d", "m"),
    ("mass_kg", "m", "kg"),
    ("wheel_mass_kg", "m_w", "kg"),
    ("yaw_inertia_kg_m2", "I", "kg·m²"),
    ("wheel_inertia_kg_m2", "I_w", "kg·m²"),
    ("wheel_yaw_inertia_kg_m2", "I_m", "kg·m²"),
    ("user_yaw_inertia_kg_m2", "I_p", "kg·m²"),
    ("gravity_m_s2", "g", "m/s²"),
    ("mu_coulomb", "μc", "1"),
    ("mu_viscous_nm_s_per_rad", "μv", "N·m·s/rad"),
    ("c1_per_s", "C1", "1/s"),
    ("battery_v", "V_bat", "V"),
    ("coulomb_eps_rad_s", "ε_c", "rad/s"),
];

/// The paces a simulation can run at, × real time.
pub const SPEEDS: [f64; 4] = [1.0, 2.0, 5.0, 10.0];

/// The form as sent: numbers as typed.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Form {
    /// Table 1 keys to the text in their fields.
    pub params: BTreeMap<String, String>,
    /// Simulation time, s.
    pub duration_s: String,
    /// Slope at the start, degrees.
    pub slope_deg: String,
    /// `open-loop`, `clf` or `clf-observer`.
    pub controller: String,
    /// × real time.
    pub speed: String,
}

impl Form {
    /// The console's defaults: Table 1, flat, 40 s (the paper's run), CLF, 1×.
    pub fn defaults() -> Form {
        let p = serde_json::to_value(Params::TABLE_1).unwrap_or_default();
        let params = PARAM_FIELDS.iter().map(|(k, _, _)| (k.to_string(), p.get(k).map(|v| v.to_string()).unwrap_or_default())).collect();
        Form { params, duration_s: "40".into(), slope_deg: "0".into(), controller: "clf".into(), speed: "1".into() }
    }
}

/// A checked form.
#[derive(Debug, Clone)]
pub struct Checked {
    /// The scenario (no timeline: the page drives the joystick).
    pub scenario: Scenario,
    /// The controller.
    pub kind: ControllerKind,
    /// × real time.
    pub speed: f64,
}

/// Field names (`params.mass_kg`, `duration_s`, …) to why they were refused.
pub type FieldErrors = BTreeMap<String, String>;

/// Reads a number as typed: decimal or exponent notation, finite.
pub fn number(text: &str) -> Result<f64, String> {
    let t = text.trim();
    if t.is_empty() {
        return Err("a number is needed".into());
    }
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("not a number: {t:?}")),
    }
}

#[derive(Clone)]
struct Numbers {
    params: BTreeMap<String, f64>,
    duration_s: f64,
    slope_deg: f64,
}

/// The paper's scenario file, compiled in: the console takes its reference
/// shaping and CLF tuning from it (0.5 m/s full forward, as in the paper's
/// study), so a console run is the paper's setting with the page's timeline.
pub const PAPER_SCENARIO: &str = include_str!("../../config/scenarios/paper-4deg.toml");

/// The shaping and tuning sections every console run uses.
pub fn controller_sections() -> (epw_control::ShaperLimits, epw_control::ClfConfig) {
    static SECTIONS: std::sync::OnceLock<(epw_control::ShaperLimits, epw_control::ClfConfig)> = std::sync::OnceLock::new();
    *SECTIONS.get_or_init(|| match Scenario::parse(PAPER_SCENARIO) {
        Ok(s) => (s.shaping, s.clf),
        Err(_) => (epw_control::ShaperLimits::default(), epw_control::ClfConfig::default()),
    })
}

fn sections_text() -> String {
    let (shaping, clf) = controller_sections();
    let mut s = String::new();
    if let Ok(t) = toml::to_string(&shaping) {
        let _ = writeln!(s, "[shaping]\n{t}");
    }
    if let Ok(t) = toml::to_string(&clf) {
        let _ = writeln!(s, "[clf]\n{t}");
    }
    s
}

fn scenario_text(n: &Numbers) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "duration_s = {:?}", n.duration_s);
    let _ = writeln!(s, "[params]");
    for (k, v) in &n.params {
        let _ = writeln!(s, "{k} = {v:?}");
    }
    let _ = writeln!(s, "[ground]\nslope_deg = {:?}", n.slope_deg);
    s.push_str(&sections_text());
    s
}

fn field_of(scenario_key: &str) -> String {
    match scenario_key {
        "ground.slope_deg" => "slope_deg".into(),
        k => k.into(),
    }
}

/// Checks the form: every field alone against the defaults (so each gets
/// its reason), then all together.
pub fn check(form: &Form) -> Result<Checked, FieldErrors> {
    let defaults = Form::defaults();
    let default_numbers = Numbers {
        params: defaults.params.iter().map(|(k, v)| (k.clone(), number(v).unwrap_or(0.0))).collect(),
        duration_s: 40.0,
        slope_deg: 0.0,
    };
    let mut errors = FieldErrors::new();
    let mut all = default_numbers.clone();
    let try_one =
        |errors: &mut FieldErrors, field: String, text: &str, set: &dyn Fn(&mut Numbers, f64), all: &mut Numbers| match number(text) {
            Err(e) => {
                errors.insert(field, e);
            }
            Ok(v) => {
                let mut one = default_numbers.clone();
                set(&mut one, v);
                set(all, v);
                if let Err(e) = Scenario::parse(&scenario_text(&one)) {
                    errors.insert(field_of(&e.key), e.reason);
                }
            }
        };
    for (key, text) in &form.params {
        if !PARAM_FIELDS.iter().any(|(k, _, _)| k == key) {
            errors.insert(format!("params.{key}"), "not a Table 1 parameter".into());
            continue;
        }
        let k = key.clone();
        try_one(
            &mut errors,
            format!("params.{key}"),
            text,
            &move |n: &mut Numbers, v| {
                n.params.insert(k.clone(), v);
            },
            &mut all,
        );
    }
    try_one(&mut errors, "duration_s".into(), &form.duration_s, &|n: &mut Numbers, v| n.duration_s = v, &mut all);
    try_one(&mut errors, "slope_deg".into(), &form.slope_deg, &|n: &mut Numbers, v| n.slope_deg = v, &mut all);
    let kind = ControllerKind::from_name(form.controller.trim());
    if kind.is_none() {
        errors.insert("controller".into(), format!("one of open-loop, clf, clf-observer (got {:?})", form.controller));
    }
    let speed = match number(&form.speed) {
        Ok(v) if SPEEDS.contains(&v) => Some(v),
        Ok(v) => {
            errors.insert("speed".into(), format!("one of 1, 2, 5, 10 × real time (got {v})"));
            None
        }
        Err(e) => {
            errors.insert("speed".into(), e);
            None
        }
    };
    if !errors.is_empty() {
        return Err(errors);
    }
    match Scenario::parse(&scenario_text(&all)) {
        Ok(scenario) => Ok(Checked { scenario, kind: kind.unwrap_or(ControllerKind::Clf), speed: speed.unwrap_or(1.0) }),
        Err(e) => Err(FieldErrors::from([(field_of(&e.key), e.reason)])),
    }
}

/// What happened during a run, for the saved scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TimelineEvent {
    /// The joystick moved.
    Joystick {
        /// When, s.
        t_s: f64,
        /// Right deflection.
        x: f64,
        /// Forward deflection.
        y: f64,
    },
    /// The slope changed.
    Slope {
        /// When, s.
        t_s: f64,
        /// Slope, degrees.
        deg: f64,
    },
    /// A disturbance was injected.
    Disturb {
        /// 0 = R, 1 = L.
        motor: usize,
        /// N·m.
        torque_nm: f64,
        /// s.
        start_s: f64,
        /// s.
        duration_s: f64,
    },
}

/// The run as a scenario file: the checked form, and the joystick moves and
/// disturbances made during the run, so `epw simulate --scenario` repeats
/// it. A scenario holds one ground: later slope changes are listed as
/// comments.
pub fn scenario_toml(checked: &Checked, events: &[TimelineEvent]) -> String {
    let s = &checked.scenario;
    let mut t = String::new();
    let _ = writeln!(t, "# Saved by the epw simulator console (epw console).");
    let _ = writeln!(t, "# Run it again: epw simulate --scenario THIS_FILE --out out/console");
    let _ = writeln!(t, "name = \"console-run\"");
    let _ = writeln!(t, "description = \"A run made in the simulator console with the {} controller\"", checked.kind.name());
    let _ = writeln!(t, "duration_s = {:?}", s.duration_s);
    let _ = writeln!(t, "control_rate_hz = {:?}", s.control_rate_hz);
    let _ = writeln!(t, "substeps = {}\n", s.substeps);
    let _ = writeln!(t, "[params]");
    let p = serde_json::to_value(s.params).unwrap_or_default();
    for (k, sym, unit) in PARAM_FIELDS {
        if let Some(v) = p.get(k).and_then(|v| v.as_f64()) {
            let _ = writeln!(t, "{k} = {v:?}   # {sym}, {unit}");
        }
    }
    let _ = writeln!(t, "\n{}", sections_text().trim_end());
    let _ = writeln!(
        t,
        "\n[ground]\nslope_deg = {:?}\nuphill_direction_deg = {:?}",
        s.ground.slope_rad.to_degrees(),
        s.ground.uphill_direction_rad.to_degrees()
    );
    for e in events {
        if let TimelineEvent::Slope { t_s, deg } = e {
            let _ = writeln!(t, "# at t = {t_s:.3} s the slope was set to {deg}° (a scenario file holds one ground)");
        }
    }
    let mut last_t = f64::NEG_INFINITY;
    for e in events {
        if let TimelineEvent::Joystick { t_s, x, y } = *e {
            if t_s >= s.duration_s {
                continue;
            }
            // Two moves in one control period: the later one is what the run used.
            let t_s = if t_s <= last_t { last_t + s.dt_s() } else { t_s };
            last_t = t_s;
            let name = JoystickPosition::NAMES.iter().find(|n| JoystickPosition::named(n) == Some(JoystickPosition { x, y }));
            let _ = writeln!(t, "\n[[joystick]]\nt_s = {t_s:?}");
            match name {
                Some(n) => drop(writeln!(t, "position = \"{n}\"")),
                None => drop(writeln!(t, "x = {x:?}\ny = {y:?}")),
            }
        }
    }
    for e in events {
        if let TimelineEvent::Disturb { motor, torque_nm, start_s, duration_s } = *e {
            let m = if motor == 0 { "R" } else { "L" };
            let _ = writeln!(
                t,
                "\n[[disturbance]]\nmotor = \"{m}\"\ntorque_nm = {torque_nm:?}\nstart_s = {start_s:?}\nduration_s = {duration_s:?}"
            );
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_pass_and_are_table_1() {
        let c = check(&Form::defaults()).unwrap();
        assert_eq!(c.scenario.params, Params::TABLE_1);
        assert_eq!(c.scenario.duration_s, 40.0);
        assert_eq!(c.kind, ControllerKind::Clf);
    }

    #[test]
    fn each_bad_field_gets_its_own_reason() {
        let mut f = Form::defaults();
        f.params.insert("mass_kg".into(), "-150".into());
        f.params.insert("ra_ohm".into(), "abc".into());
        f.slope_deg = "95".into();
        f.duration_s = "1e9".into();
        f.controller = "pid".into();
        let e = check(&f).unwrap_err();
        assert!(e["params.mass_kg"].contains("-150"), "{e:?}");
        assert!(e["params.ra_ohm"].contains("not a number"), "{e:?}");
        assert!(e["slope_deg"].contains("90"), "{e:?}");
        assert!(e["duration_s"].contains("3600"), "{e:?}");
        assert!(e.contains_key("controller"));
        assert_eq!(e.len(), 5, "{e:?}");
        // The slope field alone, as the page checks it on Enter.
        let slope = |t: &str| check(&Form { slope_deg: t.into(), ..Form::defaults() });
        assert!(slope("95").unwrap_err().contains_key("slope_deg"));
        assert!(slope("4°").unwrap_err()["slope_deg"].contains("not a number"));
        assert!((slope(" 4 ").unwrap().scenario.ground.slope_rad.to_degrees() - 4.0).abs() < 1e-12);
    }

    #[test]
    fn the_saved_scenario_reads_back_with_its_timeline() {
        let mut f = Form::defaults();
        f.params.insert("mass_kg".into(), "120".into());
        f.slope_deg = "4".into();
        f.controller = "clf-observer".into();
        let c = check(&f).unwrap();
        let events = [
            TimelineEvent::Joystick { t_s: 1.0, x: 0.0, y: 1.0 },
            TimelineEvent::Slope { t_s: 2.0, deg: 6.0 },
            TimelineEvent::Joystick { t_s: 3.0, x: 0.25, y: 0.5 },
            TimelineEvent::Disturb { motor: 0, torque_nm: 3.0, start_s: 4.0, duration_s: 1.5 },
        ];
        let text = scenario_toml(&c, &events);
        let back = Scenario::parse(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(back.params.mass_kg, 120.0);
        assert!((back.ground.slope_rad.to_degrees() - 4.0).abs() < 1e-9);
        assert_eq!(back.joystick.len(), 2);
        assert_eq!(back.joystick[0].label, Some("N"));
        assert_eq!(back.joystick[1].position, JoystickPosition { x: 0.25, y: 0.5 });
        assert_eq!(back.disturbances.len(), 1);
        assert_eq!(back.disturbances[0].start_s, 4.0);
        assert!(text.contains("slope was set to 6°"));
        assert_eq!((back.shaping, back.clf), controller_sections());
        assert_eq!(controller_sections().0.max_forward_m_s, 0.5, "the paper's shaping");
    }
}
