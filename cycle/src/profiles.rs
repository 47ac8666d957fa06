//! Drive profiles: named sets of shaping limits and joystick conditioning
//! (indoor, outdoor, attendant), switched only at standstill by the
//! joystick's profile button (the next in the list) or the status socket
//! (`epwd profile NAME`).
//!
//! In the configuration each `[[profiles]]` entry has a `name` and a
//! `shaping` table of the `[shaping]` keys it changes; what it does not
//! name is `[shaping]`'s. The first profile is active at start. The scan
//! cycle holds them as a fixed array ([`ProfileSet`]) and knows them by
//! number; the names stay with the service.

use crate::inputs::{InputsConfig, ProfileInput};
use epw_model::check::KeyError;

use epw_control::ShaperLimits;
use serde::{Deserialize, Serialize};

/// At most this many profiles (DaemonStatus carries the number in 4 bits;
/// the cycle keeps a fixed array).
pub const MAX_PROFILES: usize = 8;

/// One `[[profiles]]` entry as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveProfile {
    /// Its name (`epwd profile NAME`, `epwd status`): 1 to 32 letters,
    /// digits, `-` or `_`.
    pub name: String,
    /// The `[shaping]` keys it changes.
    #[serde(default)]
    pub shaping: toml::Table,
    /// An autonomy (the ROS 2 bridge's AutonomyCommand) may drive in this
    /// profile once the user hands over (docs/ros2.md). Off unless set.
    #[serde(default)]
    pub autonomy: bool,
    /// The input that drives in this profile: `joystick` (unless set),
    /// `switches`, `sip_puff` or `head_array` (docs/driving.md, "Inputs").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<String>,
    /// How it drives: `proportional` (the joystick's and the head array's),
    /// `momentary` (the switches' and sip-and-puff's unless set),
    /// `latched` or `scanning` (these two only with `[inputs]
    /// stop_switch`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive: Option<String>,
}

impl DriveProfile {
    /// A profile of this name changing these `[shaping]` keys.
    pub fn new(name: &str, keys: &[(&str, f64)]) -> DriveProfile {
        DriveProfile {
            name: name.into(),
            shaping: keys.iter().map(|(k, v)| (k.to_string(), toml::Value::Float(*v))).collect(),
            autonomy: false,
            input: None,
            drive: None,
        }
    }

    /// The shipped three: outdoor (the `[shaping]` limits as they are),
    /// indoor (slower, gentler, tighter turns) and attendant (for a
    /// companion walking behind with the attendant control: walking pace,
    /// soft starts).
    pub fn shipped() -> Vec<DriveProfile> {
        vec![
            DriveProfile::new("outdoor", &[]),
            DriveProfile::new(
                "indoor",
                &[("max_forward_m_s", 0.5), ("max_reverse_m_s", 0.3), ("max_accel_m_s2", 0.35), ("max_yaw_rate_rad_s", 0.6)],
            ),
            DriveProfile::new(
                "attendant",
                &[
                    ("max_forward_m_s", 0.6),
                    ("max_reverse_m_s", 0.3),
                    ("max_accel_m_s2", 0.3),
                    ("max_jerk_m_s3", 1.0),
                    ("max_yaw_rate_rad_s", 0.5),
                ],
            ),
        ]
    }
}

/// The profiles resolved, for the cycle: `Copy`, no heap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileSet {
    limits: [ShaperLimits; MAX_PROFILES],
    autonomy: [bool; MAX_PROFILES],
    inputs: [ProfileInput; MAX_PROFILES],
    len: usize,
}

impl ProfileSet {
    /// One profile.
    pub fn single(limits: ShaperLimits) -> ProfileSet {
        ProfileSet {
            limits: [limits; MAX_PROFILES],
            autonomy: [false; MAX_PROFILES],
            inputs: [ProfileInput::default(); MAX_PROFILES],
            len: 1,
        }
    }

    /// The same with profile `i` (where there is one) driven by `input`.
    pub fn with_input(mut self, i: usize, input: ProfileInput) -> ProfileSet {
        if i < self.len {
            self.inputs[i] = input;
        }
        self
    }

    /// The input of profile `i` (the joystick where there is none).
    pub fn input(&self, i: usize) -> ProfileInput {
        if i < self.len { self.inputs[i] } else { ProfileInput::default() }
    }

    /// Whether any profile drives by an alternative input (then epwd
    /// sends InputStatus).
    pub fn any_alternative_input(&self) -> bool {
        self.inputs[..self.len].iter().any(|p| p.kind != can_proto::InputKind::Joystick)
    }

    /// The same with autonomy allowed in profile `i` (where there is one).
    pub fn with_autonomy(mut self, i: usize, allowed: bool) -> ProfileSet {
        if i < self.len {
            self.autonomy[i] = allowed;
        }
        self
    }

    /// Whether an autonomy may drive in profile `i`.
    pub fn allows_autonomy(&self, i: usize) -> bool {
        i < self.len && self.autonomy[i]
    }

    /// How many.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never: a set has at least one.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The limits of profile `i`, if there is one.
    pub fn get(&self, i: usize) -> Option<&ShaperLimits> {
        (i < self.len).then(|| &self.limits[i])
    }

    /// The profiles over `base` (`[shaping]`): each entry's keys merged onto
    /// it, validated; with no entries, one profile `default` that is `base`.
    /// Each profile's `input` and `drive` are checked against `inputs`.
    /// Errors name `profiles[i].…`.
    pub fn resolve(base: &ShaperLimits, entries: &[DriveProfile], inputs: &InputsConfig) -> Result<(ProfileSet, Vec<String>), KeyError> {
        if entries.is_empty() {
            return Ok((ProfileSet::single(*base), vec!["default".into()]));
        }
        if entries.len() > MAX_PROFILES {
            return Err(KeyError::new("profiles", format!("at most {MAX_PROFILES} profiles (got {})", entries.len())));
        }
        let base_table = match toml::Value::try_from(base) {
            Ok(toml::Value::Table(t)) => t,
            _ => return Err(KeyError::new("shaping", "does not serialise")),
        };
        let mut set = ProfileSet::single(*base);
        let mut names = Vec::with_capacity(entries.len());
        for (i, p) in entries.iter().enumerate() {
            let key = |k: &str| format!("profiles[{i}].{k}");
            let ok_name =
                !p.name.is_empty() && p.name.len() <= 32 && p.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
            if !ok_name {
                return Err(KeyError::new(key("name"), format!("must be 1 to 32 letters, digits, - or _ (got {:?})", p.name)));
            }
            if names.contains(&p.name) {
                return Err(KeyError::new(key("name"), format!("{:?} is the name of an earlier profile", p.name)));
            }
            let mut t = base_table.clone();
            for (k, v) in &p.shaping {
                if !t.contains_key(k) {
                    return Err(KeyError::new(key(&format!("shaping.{k}")), "not a [shaping] key"));
                }
                // A whole number written for a float key is that number.
                let v = match v {
                    toml::Value::Integer(n) if t.get(k).is_some_and(|b| b.is_float()) => toml::Value::Float(*n as f64),
                    v => v.clone(),
                };
                t.insert(k.clone(), v);
            }
            let limits: ShaperLimits =
                toml::Value::Table(t).try_into().map_err(|e: toml::de::Error| KeyError::new(key("shaping"), e.message()))?;
            limits.validate().map_err(|e| e.within("shaping").within(&format!("profiles[{i}]")))?;
            if !limits.enabled {
                return Err(KeyError::new(key("shaping.enabled"), "must be true: unshaped steps are for the simulator only"));
            }
            let input = ProfileInput::parse(p.input.as_deref(), p.drive.as_deref(), inputs, &format!("profiles[{i}]"))?;
            if p.autonomy && input.kind != can_proto::InputKind::Joystick {
                return Err(KeyError::new(
                    key("autonomy"),
                    "an autonomy hands back to the joystick's deflection: allowed only in a profile the joystick drives",
                ));
            }
            set.limits[i] = limits;
            set.autonomy[i] = p.autonomy;
            set.inputs[i] = input;
            names.push(p.name.clone());
        }
        set.len = entries.len();
        Ok((set, names))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_are_shaping_with_their_changes() {
        let base = ShaperLimits::default();
        let (set, names) = ProfileSet::resolve(&base, &DriveProfile::shipped(), &InputsConfig::default()).unwrap();
        assert_eq!(names, ["outdoor", "indoor", "attendant"]);
        assert_eq!(set.len(), 3);
        assert_eq!(set.get(0), Some(&base));
        let indoor = set.get(1).unwrap();
        assert_eq!((indoor.max_forward_m_s, indoor.max_accel_m_s2, indoor.max_jerk_m_s3), (0.5, 0.35, base.max_jerk_m_s3));
        assert_eq!(set.get(3), None);
        let (one, names) = ProfileSet::resolve(&base, &[], &InputsConfig::default()).unwrap();
        assert_eq!((one.len(), names), (1, vec!["default".to_string()]));
    }

    #[test]
    fn bad_profiles_are_refused_by_key() {
        let base = ShaperLimits::default();
        let bad =
            |p: DriveProfile| ProfileSet::resolve(&base, &[DriveProfile::new("a", &[]), p], &InputsConfig::default()).unwrap_err().key;
        assert_eq!(bad(DriveProfile::new("a", &[])), "profiles[1].name");
        assert_eq!(bad(DriveProfile::new("b c", &[])), "profiles[1].name");
        assert_eq!(bad(DriveProfile::new("b", &[("max_speed", 1.0)])), "profiles[1].shaping.max_speed");
        assert_eq!(bad(DriveProfile::new("b", &[("max_forward_m_s", -1.0)])), "profiles[1].shaping.max_forward_m_s");
        let mut off = DriveProfile::new("b", &[]);
        off.shaping.insert("enabled".into(), toml::Value::Boolean(false));
        assert_eq!(bad(off), "profiles[1].shaping.enabled");
        let mut text = DriveProfile::new("b", &[]);
        text.shaping.insert("deadband".into(), toml::Value::String("x".into()));
        assert_eq!(bad(text), "profiles[1].shaping");
        let many: Vec<DriveProfile> = (0..9).map(|i| DriveProfile::new(&format!("p{i}"), &[])).collect();
        assert_eq!(ProfileSet::resolve(&base, &many, &InputsConfig::default()).unwrap_err().key, "profiles");
        // A whole number for a float key.
        let mut int = DriveProfile::new("b", &[]);
        int.shaping.insert("max_forward_m_s".into(), toml::Value::Integer(1));
        let (set, _) = ProfileSet::resolve(&base, &[int], &InputsConfig::default()).unwrap();
        assert_eq!(set.get(0).unwrap().max_forward_m_s, 1.0);
    }

    #[test]
    fn a_profile_chooses_its_input_and_latching_needs_a_stop_switch() {
        let base = ShaperLimits::default();
        let with = |input: &str, drive: &str| DriveProfile {
            input: Some(input.into()),
            drive: Some(drive.into()),
            ..DriveProfile::new("switch", &[("max_forward_m_s", 0.8)])
        };
        let entries = [DriveProfile::new("joy", &[]), with("switches", "latched")];
        let e = ProfileSet::resolve(&base, &entries, &InputsConfig::default()).unwrap_err();
        assert_eq!(e.key, "profiles[1].drive", "{e:?}");
        let wired = InputsConfig { stop_switch: true, ..InputsConfig::default() };
        let (set, _) = ProfileSet::resolve(&base, &entries, &wired).unwrap();
        assert_eq!(set.input(0), ProfileInput::default());
        assert_eq!(set.input(1), ProfileInput { kind: can_proto::InputKind::Switches, mode: can_proto::DriveMode::Latched });
        assert!(set.any_alternative_input());
        let mut auto = with("head_array", "proportional");
        auto.autonomy = true;
        assert_eq!(ProfileSet::resolve(&base, &[auto], &wired).unwrap_err().key, "profiles[0].autonomy");
    }
}
