//! `[seating]`: whether a seat module is fitted, its silence bound, how
//! close a memory position must land, each actuator's range, rate and
//! speed bands, and up to four memory positions. Fixed-size (the cycle's
//! setup is `Copy` and allocates nothing): bands and memories are read
//! from TOML lists and checked here, naming the key.

use can_proto::Actuator;
use epw_model::check::KeyError;
use serde::{Deserialize, Serialize};

/// The most speed bands an actuator has.
pub const MAX_BANDS: usize = 4;
/// The most memory positions.
pub const MAX_MEMORIES: usize = 4;

/// One speed band: up to `up_to_deg` the drive's top speed is at most
/// `max_speed_m_s` (infinite: the profile's own).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Band {
    /// The band's upper angle, degrees.
    pub up_to_deg: f64,
    /// The top speed within it, m/s (omitted: the profile's).
    #[serde(default = "no_cap", skip_serializing_if = "is_no_cap")]
    pub max_speed_m_s: f64,
}

fn no_cap() -> f64 {
    f64::INFINITY
}

fn is_no_cap(x: &f64) -> bool {
    x.is_infinite()
}

/// One actuator: its travel, how fast it moves, its speed bands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawActuator", into = "RawActuator")]
pub struct ActuatorConfig {
    /// The lowest angle it reaches, degrees.
    pub min_deg: f64,
    /// The highest, degrees.
    pub max_deg: f64,
    /// The fastest it moves, deg/s (the plausibility check's bound).
    pub rate_deg_s: f64,
    /// The bands, ascending; above the last, driving is locked. None:
    /// this actuator does not limit the drive.
    pub bands: [Band; MAX_BANDS],
    /// How many of `bands` are used.
    pub n_bands: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawActuator {
    min_deg: f64,
    max_deg: f64,
    rate_deg_s: f64,
    #[serde(default)]
    bands: Vec<Band>,
}

impl TryFrom<RawActuator> for ActuatorConfig {
    type Error = String;
    fn try_from(r: RawActuator) -> Result<Self, String> {
        if r.bands.len() > MAX_BANDS {
            return Err(format!("bands: at most {MAX_BANDS} (got {})", r.bands.len()));
        }
        let mut bands = [Band { up_to_deg: 0.0, max_speed_m_s: f64::INFINITY }; MAX_BANDS];
        bands[..r.bands.len()].copy_from_slice(&r.bands);
        Ok(ActuatorConfig { min_deg: r.min_deg, max_deg: r.max_deg, rate_deg_s: r.rate_deg_s, bands, n_bands: r.bands.len() })
    }
}

impl From<ActuatorConfig> for RawActuator {
    fn from(a: ActuatorConfig) -> Self {
        RawActuator { min_deg: a.min_deg, max_deg: a.max_deg, rate_deg_s: a.rate_deg_s, bands: a.bands().to_vec() }
    }
}

impl ActuatorConfig {
    fn new(min_deg: f64, max_deg: f64, rate_deg_s: f64, list: &[(f64, f64)]) -> ActuatorConfig {
        let mut bands = [Band { up_to_deg: 0.0, max_speed_m_s: f64::INFINITY }; MAX_BANDS];
        for (b, &(up_to_deg, max_speed_m_s)) in bands.iter_mut().zip(list) {
            *b = Band { up_to_deg, max_speed_m_s };
        }
        ActuatorConfig { min_deg, max_deg, rate_deg_s, bands, n_bands: list.len() }
    }

    /// The bands in use.
    pub fn bands(&self) -> &[Band] {
        &self.bands[..self.n_bands.min(MAX_BANDS)]
    }

    fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::all_in_range(&[
            ("min_deg", self.min_deg, -90.0, 90.0),
            ("max_deg", self.max_deg, -90.0, 100.0),
            ("rate_deg_s", self.rate_deg_s, 0.1, 30.0),
        ])?;
        if self.max_deg <= self.min_deg {
            return Err(KeyError::new("max_deg", format!("must be above min_deg ({}; got {})", self.min_deg, self.max_deg)));
        }
        let mut last = f64::NEG_INFINITY;
        for (i, b) in self.bands().iter().enumerate() {
            let key = format!("bands[{i}]");
            if !(b.up_to_deg.is_finite() && b.up_to_deg > last && b.up_to_deg >= self.min_deg) {
                return Err(KeyError::new(
                    format!("{key}.up_to_deg"),
                    format!("must rise band by band from min_deg ({}; got {})", self.min_deg, b.up_to_deg),
                ));
            }
            if b.max_speed_m_s.is_nan() || b.max_speed_m_s < 0.0 {
                return Err(KeyError::new(format!("{key}.max_speed_m_s"), format!("must be 0 or more (got {})", b.max_speed_m_s)));
            }
            last = b.up_to_deg;
        }
        Ok(())
    }
}

/// A memory position: the angle each actuator goes to (`None`: left
/// where it is).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemoryPosition {
    /// Tilt, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_deg: Option<f64>,
    /// Recline, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recline_deg: Option<f64>,
    /// Leg rests, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub legs_deg: Option<f64>,
    /// Lift, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_deg: Option<f64>,
}

impl MemoryPosition {
    /// `[tilt, recline, legs, lift]`.
    pub fn targets(&self) -> [Option<f64>; 4] {
        [self.tilt_deg, self.recline_deg, self.legs_deg, self.lift_deg]
    }
}

/// `[seating]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawSeating", into = "RawSeating")]
pub struct SeatingConfig {
    /// A seat module is fitted: its SeatStatus is required (silent: a
    /// drive inhibit) and epwd sends SeatCommand.
    pub enabled: bool,
    /// A SeatStatus older than this is silent, ms.
    pub timeout_ms: f64,
    /// A SeatRequest older than this has been let go, ms.
    pub request_timeout_ms: f64,
    /// A memory position's actuator stops within this of its target,
    /// degrees (it lands within it plus what moves in a status period and
    /// a command period: 0.4° at 4°/s).
    pub landing_deg: f64,
    /// An angle this far beyond its actuator's travel is implausible,
    /// degrees.
    pub range_margin_deg: f64,
    /// An actuator not commanded that moves this far from where it settled
    /// is implausible (moving by itself), degrees.
    pub uncommanded_deg: f64,
    /// `[tilt, recline, legs, lift]`.
    pub actuators: [ActuatorConfig; 4],
    /// The memory positions, 1 to `n_memories` in SeatRequest.
    pub memories: [MemoryPosition; MAX_MEMORIES],
    /// How many of `memories` are set.
    pub n_memories: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawSeating {
    enabled: bool,
    timeout_ms: f64,
    request_timeout_ms: f64,
    landing_deg: f64,
    range_margin_deg: f64,
    uncommanded_deg: f64,
    tilt: ActuatorConfig,
    recline: ActuatorConfig,
    legs: ActuatorConfig,
    lift: ActuatorConfig,
    memory: Vec<MemoryPosition>,
}

impl Default for RawSeating {
    fn default() -> Self {
        SeatingConfig::default().into()
    }
}

impl TryFrom<RawSeating> for SeatingConfig {
    type Error = String;
    fn try_from(r: RawSeating) -> Result<Self, String> {
        if r.memory.len() > MAX_MEMORIES {
            return Err(format!("memory: at most {MAX_MEMORIES} positions (got {})", r.memory.len()));
        }
        let mut memories = [MemoryPosition::default(); MAX_MEMORIES];
        memories[..r.memory.len()].copy_from_slice(&r.memory);
        Ok(SeatingConfig {
            enabled: r.enabled,
            timeout_ms: r.timeout_ms,
            request_timeout_ms: r.request_timeout_ms,
            landing_deg: r.landing_deg,
            range_margin_deg: r.range_margin_deg,
            uncommanded_deg: r.uncommanded_deg,
            actuators: [r.tilt, r.recline, r.legs, r.lift],
            memories,
            n_memories: r.memory.len(),
        })
    }
}

impl From<SeatingConfig> for RawSeating {
    fn from(c: SeatingConfig) -> Self {
        let [tilt, recline, legs, lift] = c.actuators;
        RawSeating {
            enabled: c.enabled,
            timeout_ms: c.timeout_ms,
            request_timeout_ms: c.request_timeout_ms,
            landing_deg: c.landing_deg,
            range_margin_deg: c.range_margin_deg,
            uncommanded_deg: c.uncommanded_deg,
            tilt,
            recline,
            legs,
            lift,
            memory: c.memories().to_vec(),
        }
    }
}

impl Default for SeatingConfig {
    /// A power seat as commercial chairs fit it: tilt to 45° (the drive
    /// slowed from 8°, locked above 30°), recline to 60° (slowed from
    /// 15°), leg rests to 80° (slowed above 45°), a lift to 40° of its arm
    /// (slowed from 3°, locked above 15°); one memory position, the
    /// driving position (everything down).
    fn default() -> Self {
        let mut memories = [MemoryPosition::default(); MAX_MEMORIES];
        memories[0] = MemoryPosition { tilt_deg: Some(0.0), recline_deg: Some(0.0), legs_deg: Some(0.0), lift_deg: Some(0.0) };
        SeatingConfig {
            enabled: false,
            timeout_ms: 200.0,
            request_timeout_ms: 150.0,
            landing_deg: 0.5,
            range_margin_deg: 3.0,
            uncommanded_deg: 1.0,
            actuators: [
                ActuatorConfig::new(0.0, 45.0, 4.0, &[(8.0, f64::INFINITY), (20.0, 0.6), (30.0, 0.25)]),
                ActuatorConfig::new(0.0, 60.0, 4.0, &[(15.0, f64::INFINITY), (35.0, 0.6), (60.0, 0.4)]),
                ActuatorConfig::new(0.0, 80.0, 5.0, &[(45.0, f64::INFINITY), (80.0, 0.6)]),
                ActuatorConfig::new(0.0, 40.0, 3.0, &[(3.0, f64::INFINITY), (15.0, 0.4)]),
            ],
            memories,
            n_memories: 1,
        }
    }
}

impl SeatingConfig {
    /// The memory positions set.
    pub fn memories(&self) -> &[MemoryPosition] {
        &self.memories[..self.n_memories.min(MAX_MEMORIES)]
    }

    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::all_in_range(&[
            ("timeout_ms", self.timeout_ms, 60.0, 1000.0),
            ("request_timeout_ms", self.request_timeout_ms, 60.0, 1000.0),
            ("landing_deg", self.landing_deg, 0.1, 1.0),
            ("range_margin_deg", self.range_margin_deg, 0.5, 20.0),
            ("uncommanded_deg", self.uncommanded_deg, 0.3, 10.0),
        ])?;
        for (a, c) in Actuator::MOVABLE.iter().zip(&self.actuators) {
            c.validate().map_err(|e| e.within(a.key()))?;
        }
        for (i, m) in self.memories().iter().enumerate() {
            for ((a, c), t) in Actuator::MOVABLE.iter().zip(&self.actuators).zip(m.targets()) {
                if let Some(t) = t
                    && !(t >= c.min_deg && t <= c.max_deg)
                {
                    return Err(KeyError::new(
                        format!("memory[{i}].{}_deg", a.key()),
                        format!("must be within the {} actuator's travel [{}, {}] (got {t})", a.key(), c.min_deg, c.max_deg),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seating_reads_from_toml_and_names_the_bad_key() {
        let c: SeatingConfig = toml::from_str(
            "enabled = true\n[tilt]\nmin_deg = 0.0\nmax_deg = 40.0\nrate_deg_s = 3.0\n\
             bands = [{ up_to_deg = 5.0 }, { up_to_deg = 20.0, max_speed_m_s = 0.5 }]\n\
             [[memory]]\ntilt_deg = 10.0\n[[memory]]\nlift_deg = 0.0\n",
        )
        .unwrap();
        assert!(c.enabled);
        assert_eq!(c.actuators[0].bands().len(), 2);
        assert!(c.actuators[0].bands()[0].max_speed_m_s.is_infinite());
        assert_eq!(c.memories().len(), 2);
        assert_eq!(c.memories()[1].targets(), [None, None, None, Some(0.0)]);
        assert_eq!(c.actuators[3], SeatingConfig::default().actuators[3], "the others keep their defaults");
        c.validate().unwrap();
        // Back to TOML and again: the same.
        let again: SeatingConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(again, c);
        let bad = SeatingConfig { landing_deg: 2.0, ..c };
        assert_eq!(bad.validate().unwrap_err().key, "landing_deg");
        let mut bad = c;
        bad.actuators[0].bands[1].up_to_deg = 4.0;
        assert_eq!(bad.validate().unwrap_err().key, "tilt.bands[1].up_to_deg");
        let mut bad = c;
        bad.memories[0].tilt_deg = Some(50.0);
        assert_eq!(bad.validate().unwrap_err().key, "memory[0].tilt_deg");
        assert!(toml::from_str::<SeatingConfig>("[tilt]\nmin_deg = 0.0\nmax_deg = 1.0\nrate_deg_s = 1.0\nkettle = 1\n").is_err());
        SeatingConfig::default().validate().unwrap();
    }
}
