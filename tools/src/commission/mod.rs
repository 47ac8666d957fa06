//! `epw commission`: the test program that finds a chair's parameters
//! (docs/commissioning.md). A pure step, like the scan cycle it drives:
//! each cycle it reads what the cycle did and returns the test voltages
//! ([`epw_cycle::cycle::ScanCycle::set_source`]); no clock, no I/O, so
//! the same program runs against the lockstep simulator, the in-memory bus
//! and a real bus ([`run_lockstep`], and `epw commission` over SocketCAN).
//!
//! Two stages, chosen by the user: on blocks (drive wheels off the ground)
//! each motor gets a pseudo-random binary sequence of voltage steps on
//! slowly changing levels (its electrical and its wheel's mechanical
//! response); on the floor, straight runs and spins on voltage ramps, and
//! a random manoeuvre (the chassis' mass and yaw inertia). Each within the
//! stage's voltage, speed and distance limits, with the supervisor active:
//! any fault, an emergency stop, a joystick deflection or a limit ends it
//! at once, and the cycle brings the chair to rest.

use epw_model::check::KeyError;

pub mod identify;
pub mod sweep;

use can_proto::{FaultCode, SupervisorState};
use epw_cycle::cycle::{ControlSource, CycleOutput};
use serde::{Deserialize, Serialize};

/// Where the chair is for the test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Drive wheels off the ground: each motor and its wheel alone.
    Blocks,
    /// On level floor with room around it: the whole chair.
    Floor,
}

impl Stage {
    /// Its name in files and messages.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Blocks => "blocks",
            Stage::Floor => "floor",
        }
    }
}

/// What the test may do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// The largest motor voltage the program applies, V.
    pub max_voltage_v: f64,
    /// A wheel faster than this ends the test, rad/s.
    pub max_speed_rad_s: f64,
    /// Travel further than this from the start ends the test (floor), m.
    pub max_distance_m: f64,
    /// A joystick deflection beyond this ends the test.
    pub max_deflection: f64,
    /// How long to wait for the supervisor to be Ready before giving up, s.
    pub ready_timeout_s: f64,
}

impl Limits {
    /// The defaults of a stage.
    pub fn for_stage(stage: Stage) -> Limits {
        match stage {
            Stage::Blocks => Limits { max_voltage_v: 12.0, max_speed_rad_s: 6.0, max_distance_m: f64::INFINITY, ..Limits::default() },
            Stage::Floor => Limits { max_voltage_v: 8.0, max_speed_rad_s: 3.5, max_distance_m: 2.5, ..Limits::default() },
        }
    }

    /// Checks each limit; the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::all_in_range(&[
            ("max_voltage_v", self.max_voltage_v, 0.5, 24.0),
            ("max_speed_rad_s", self.max_speed_rad_s, 0.1, 30.0),
            ("max_deflection", self.max_deflection, 0.01, 0.5),
            ("ready_timeout_s", self.ready_timeout_s, 0.1, 600.0),
        ])?;
        if self.max_distance_m.is_nan() || self.max_distance_m < 0.1 {
            return Err(KeyError::new("max_distance_m", format!("must be at least 0.1 (got {})", self.max_distance_m)));
        }
        Ok(())
    }
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_voltage_v: 12.0, max_speed_rad_s: 6.0, max_distance_m: 2.5, max_deflection: 0.1, ready_timeout_s: 15.0 }
    }
}

/// One motor's voltage over a segment, as a fraction of the stage's
/// voltage limit (so a lower limit scales the whole test).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wave {
    /// A constant.
    Const(f64),
    /// A straight line from one value to another over the segment.
    Ramp(f64, f64),
    /// Levels held `level_s` each, with a pseudo-random binary sequence of
    /// ± `amplitude` on top, one bit per `bit_s` (a 16-bit LFSR from `seed`).
    Prbs {
        /// The levels, in turn.
        levels: &'static [f64],
        /// How long each level lasts, s.
        level_s: f64,
        /// The sequence's amplitude.
        amplitude: f64,
        /// One bit, s.
        bit_s: f64,
        /// The LFSR's seed (non-zero).
        seed: u16,
    },
}

impl Wave {
    /// The value at `t` s into a segment of `duration_s`.
    pub fn at(&self, t: f64, duration_s: f64) -> f64 {
        match *self {
            Wave::Const(v) => v,
            Wave::Ramp(a, b) => a + (b - a) * (t / duration_s).clamp(0.0, 1.0),
            Wave::Prbs { levels, level_s, amplitude, bit_s, seed } => {
                let level = levels.get(((t / level_s) as usize).min(levels.len().saturating_sub(1))).copied().unwrap_or(0.0);
                level + amplitude * prbs_bit(seed, (t / bit_s) as u32)
            }
        }
    }
}

/// Bit `n` of the maximal-length 16-bit Fibonacci LFSR (taps 16, 14, 13,
/// 11) from `seed`, as ±1. Computed by stepping, so call it with `n`
/// growing slowly (the program's bits are 10-50 ms: at most 3000 steps).
fn prbs_bit(seed: u16, n: u32) -> f64 {
    let mut s = if seed == 0 { 0xACE1 } else { seed };
    for _ in 0..(n % 65_535) {
        let b = (s ^ (s >> 2) ^ (s >> 3) ^ (s >> 5)) & 1;
        s = (s >> 1) | (b << 15);
    }
    if s & 1 == 1 { 1.0 } else { -1.0 }
}

/// One part of the program.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// What it is, for the progress display.
    pub name: &'static str,
    /// How long it lasts, s.
    pub duration_s: f64,
    /// The right and left motors' voltages.
    pub wave: [Wave; 2],
}

/// The blocks stage: the motors at rest, then each motor on its own
/// sequence (independent, so the two need not take turns: on blocks they
/// do not interact), then clean steps, then back to rest.
pub const BLOCKS: [Segment; 4] = [
    Segment { name: "at rest (current offsets)", duration_s: 1.0, wave: [Wave::Const(0.0), Wave::Const(0.0)] },
    Segment {
        name: "random steps on each motor",
        duration_s: 16.0,
        wave: [
            Wave::Prbs {
                levels: &[0.35, 0.7, -0.35, -0.7, 0.5, -0.5, 0.15, -0.15],
                level_s: 2.0,
                amplitude: 0.25,
                bit_s: 0.005,
                seed: 0xACE1,
            },
            Wave::Prbs {
                levels: &[-0.5, 0.15, 0.7, -0.15, -0.7, 0.35, 0.5, -0.35],
                level_s: 2.0,
                amplitude: 0.25,
                bit_s: 0.006,
                seed: 0x1D2B,
            },
        ],
    },
    Segment {
        name: "voltage steps",
        duration_s: 4.0,
        wave: [
            Wave::Prbs { levels: &[0.5, 0.0, -0.5, 0.0], level_s: 1.0, amplitude: 0.0, bit_s: 1.0, seed: 1 },
            Wave::Prbs { levels: &[0.0, 0.5, 0.0, -0.5], level_s: 1.0, amplitude: 0.0, bit_s: 1.0, seed: 1 },
        ],
    },
    Segment { name: "back to rest", duration_s: 1.0, wave: [Wave::Const(0.0), Wave::Const(0.0)] },
];

/// The floor stage: straight forward and back, a spin each way, on ramps,
/// then random manoeuvres about a steady forward, backward and turning
/// speed (the wheels never stop in them: a wheel at rest may stick, and
/// its friction then says nothing), then back to rest.
pub const FLOOR: [Segment; 16] = [
    Segment { name: "at rest (current offsets)", duration_s: 1.0, wave: [Wave::Const(0.0), Wave::Const(0.0)] },
    Segment { name: "straight: forward", duration_s: 1.5, wave: [Wave::Ramp(0.0, 0.75), Wave::Ramp(0.0, 0.75)] },
    Segment { name: "straight: hold", duration_s: 1.0, wave: [Wave::Const(0.75), Wave::Const(0.75)] },
    Segment { name: "straight: back", duration_s: 3.0, wave: [Wave::Ramp(0.75, -0.75), Wave::Ramp(0.75, -0.75)] },
    Segment { name: "straight: hold back", duration_s: 1.0, wave: [Wave::Const(-0.75), Wave::Const(-0.75)] },
    Segment { name: "straight: to rest", duration_s: 1.5, wave: [Wave::Ramp(-0.75, 0.0), Wave::Ramp(-0.75, 0.0)] },
    Segment { name: "spin: left", duration_s: 1.5, wave: [Wave::Ramp(0.0, 0.75), Wave::Ramp(0.0, -0.75)] },
    Segment { name: "spin: reverse", duration_s: 3.0, wave: [Wave::Ramp(0.75, -0.75), Wave::Ramp(-0.75, 0.75)] },
    Segment { name: "spin: to rest", duration_s: 1.5, wave: [Wave::Ramp(-0.75, 0.0), Wave::Ramp(0.75, 0.0)] },
    Segment { name: "random, forward", duration_s: 3.0, wave: [RANDOM_R_FORWARD, RANDOM_L_FORWARD] },
    Segment { name: "random, backward", duration_s: 3.0, wave: [RANDOM_R_BACKWARD, RANDOM_L_BACKWARD] },
    Segment { name: "random, turning left", duration_s: 2.5, wave: [RANDOM_R_FORWARD, RANDOM_L_BACKWARD] },
    Segment { name: "random, turning right", duration_s: 2.5, wave: [RANDOM_R_BACKWARD, RANDOM_L_FORWARD] },
    Segment { name: "to rest", duration_s: 1.0, wave: [Wave::Ramp(-0.5, 0.0), Wave::Ramp(0.5, 0.0)] },
    Segment { name: "settle", duration_s: 0.5, wave: [Wave::Const(0.0), Wave::Const(0.0)] },
    Segment { name: "back to rest", duration_s: 1.0, wave: [Wave::Const(0.0), Wave::Const(0.0)] },
];

const RANDOM_R_FORWARD: Wave = Wave::Prbs { levels: &[0.55], level_s: 10.0, amplitude: 0.3, bit_s: 0.08, seed: 0x5EED };
const RANDOM_L_FORWARD: Wave = Wave::Prbs { levels: &[0.55], level_s: 10.0, amplitude: 0.3, bit_s: 0.07, seed: 0x0F0F };
const RANDOM_R_BACKWARD: Wave = Wave::Prbs { levels: &[-0.55], level_s: 10.0, amplitude: 0.3, bit_s: 0.08, seed: 0x3C3C };
const RANDOM_L_BACKWARD: Wave = Wave::Prbs { levels: &[-0.55], level_s: 10.0, amplitude: 0.3, bit_s: 0.07, seed: 0x7A7A };

/// The segments of a stage.
pub fn program(stage: Stage) -> &'static [Segment] {
    match stage {
        Stage::Blocks => &BLOCKS,
        Stage::Floor => &FLOOR,
    }
}

/// Why a test ended early.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Abort {
    /// The supervisor left Ready (a fault, an emergency stop).
    Supervisor {
        /// Its state.
        state: &'static str,
        /// Its fault.
        fault: &'static str,
    },
    /// The joystick was deflected.
    Deflection,
    /// A wheel was faster than the limit.
    Speed {
        /// The speed, rad/s.
        omega_rad_s: f64,
    },
    /// The chair went further than the limit from the start.
    Distance {
        /// How far, m.
        distance_m: f64,
    },
    /// The supervisor was not Ready in time.
    NotReady,
}

impl std::fmt::Display for Abort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Abort::Supervisor { state, fault } => write!(f, "the supervisor went to {state} ({fault})"),
            Abort::Deflection => write!(f, "the joystick was deflected"),
            Abort::Speed { omega_rad_s } => write!(f, "a wheel reached {omega_rad_s:.2} rad/s, over the limit"),
            Abort::Distance { distance_m } => write!(f, "the chair went {distance_m:.2} m from its start, over the limit"),
            Abort::NotReady => write!(f, "the supervisor was not Ready in time (drives, joystick at neutral?)"),
        }
    }
}

/// Where the test is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Waiting for the supervisor to be Ready.
    Waiting,
    /// Running segment `n`.
    Running(usize),
    /// Every segment done.
    Done,
    /// Ended early.
    Aborted(Abort),
}

/// The test program's state: a pure step.
#[derive(Debug, Clone)]
pub struct Commission {
    stage: Stage,
    limits: Limits,
    segments: &'static [Segment],
    phase: Phase,
    waited_s: f64,
    t_s: f64,
    /// Odometry from the start, in the floor's plane: x, y, heading.
    pose: [f64; 3],
    wheel_radius_m: f64,
    track_width_m: f64,
}

impl Commission {
    /// A test of `stage` within `limits`, for a chair with these wheels.
    pub fn new(stage: Stage, limits: Limits, wheel_radius_m: f64, track_width_m: f64) -> Commission {
        Commission {
            stage,
            limits,
            segments: program(stage),
            phase: Phase::Waiting,
            waited_s: 0.0,
            t_s: 0.0,
            pose: [0.0; 3],
            wheel_radius_m,
            track_width_m,
        }
    }

    /// The stage.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// Where the test is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// It has ended (done or aborted).
    pub fn finished(&self) -> bool {
        matches!(self.phase, Phase::Done | Phase::Aborted(_))
    }

    /// The whole program's length, s.
    pub fn duration_s(&self) -> f64 {
        self.segments.iter().map(|s| s.duration_s).sum()
    }

    /// Time into the program, s.
    pub fn elapsed_s(&self) -> f64 {
        self.t_s
    }

    /// One cycle: what the scan cycle did last (`out`), the joystick as
    /// the cycle heard it, the period. Returns the voltages for the next
    /// cycle, `None` once the test has ended.
    pub fn step(&mut self, out: &CycleOutput, joystick_xy: (f64, f64), dt_s: f64) -> Option<[f64; 2]> {
        match self.phase {
            Phase::Done | Phase::Aborted(_) => return None,
            Phase::Waiting => {
                if out.state == SupervisorState::Ready && joystick_xy.0.hypot(joystick_xy.1) <= self.limits.max_deflection {
                    self.phase = Phase::Running(0);
                    return Some([0.0; 2]);
                }
                self.waited_s += dt_s;
                if self.waited_s > self.limits.ready_timeout_s {
                    self.phase = Phase::Aborted(Abort::NotReady);
                }
                return None;
            }
            Phase::Running(_) => {}
        }
        if let Some(a) = self.check(out, joystick_xy, dt_s) {
            self.phase = Phase::Aborted(a);
            return None;
        }
        self.t_s += dt_s;
        let mut start = 0.0;
        for (n, s) in self.segments.iter().enumerate() {
            if self.t_s < start + s.duration_s {
                self.phase = Phase::Running(n);
                let v = self.limits.max_voltage_v;
                let t = self.t_s - start;
                return Some(s.wave.map(|w| (w.at(t, s.duration_s) * v).clamp(-v, v)));
            }
            start += s.duration_s;
        }
        self.phase = Phase::Done;
        None
    }

    fn check(&mut self, out: &CycleOutput, (jx, jy): (f64, f64), dt: f64) -> Option<Abort> {
        if out.state != SupervisorState::Ready || out.fault != FaultCode::None {
            return Some(Abort::Supervisor { state: out.state.name(), fault: out.fault.name() });
        }
        if jx.hypot(jy) > self.limits.max_deflection {
            return Some(Abort::Deflection);
        }
        let w = out.measurement.omega_rad_s;
        let fastest = if w[0].abs() >= w[1].abs() { w[0] } else { w[1] };
        if fastest.is_nan() || fastest.abs() > self.limits.max_speed_rad_s {
            return Some(Abort::Speed { omega_rad_s: fastest });
        }
        if self.stage == Stage::Floor {
            let r = self.wheel_radius_m;
            let v = 0.5 * r * (w[0] + w[1]);
            let yaw = r / self.track_width_m * (w[0] - w[1]);
            self.pose[0] += v * self.pose[2].cos() * dt;
            self.pose[1] += v * self.pose[2].sin() * dt;
            self.pose[2] += yaw * dt;
            let d = self.pose[0].hypot(self.pose[1]);
            if d > self.limits.max_distance_m {
                return Some(Abort::Distance { distance_m: d });
            }
        }
        None
    }
}

/// A test run in the lockstep simulator: the daemon's cycle (believing
/// `scenario.params`) against the emulator's world, with the bus written
/// as candump log lines on simulated time. Returns the log text and how
/// the test ended.
pub fn run_lockstep(
    scenario: &crate::sim::Scenario,
    setup: crate::sim::lockstep::DaemonSetup,
    plant_cfg: epw_plant::PlantConfig,
    stage: Stage,
    limits: Limits,
) -> Result<(String, Phase), epw_model::scenario::ScenarioError> {
    use std::fmt::Write;
    let mut ls = crate::sim::lockstep::Lockstep::with_setup(scenario, setup, plant_cfg)?;
    ls.tap();
    let dt = ls.period_s();
    let mut c = Commission::new(stage, limits, scenario.params.wheel_radius_m, scenario.params.track_width_m);
    let mut log = String::new();
    let mut settle = 0usize;
    let limit = ((c.duration_s() + limits.ready_timeout_s + 5.0) / dt) as usize;
    for _ in 0..limit {
        let t = ls.t_s;
        let s = ls.step();
        ls.drain_tap(|f| {
            let _ = can_proto::log::write_line(&mut log, t, "vcan0", f);
            log.push('\n');
        });
        let stick = ls.cycle.image().joystick.map(|(j, _)| (j.x, j.y)).unwrap_or((0.0, 0.0));
        let v = c.step(&s.daemon, stick, dt);
        ls.cycle.set_source(ControlSource::from_test(v));
        if c.finished() {
            // Half a second more: the chair at rest on the record.
            settle += 1;
            if settle > (0.5 / dt) as usize {
                break;
            }
        }
    }
    let _ = writeln!(log);
    log.pop();
    Ok((log, c.phase()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_prbs_is_balanced_and_not_periodic_within_a_segment() {
        let bits: Vec<f64> = (0..1600).map(|n| prbs_bit(0xACE1, n)).collect();
        let mean = bits.iter().sum::<f64>() / bits.len() as f64;
        assert!(mean.abs() < 0.08, "{mean}");
        let changes = bits.windows(2).filter(|w| w[0] != w[1]).count();
        assert!((600..1000).contains(&changes), "{changes}");
    }

    #[test]
    fn every_wave_stays_within_the_limit() {
        for stage in [Stage::Blocks, Stage::Floor] {
            for s in program(stage) {
                for k in 0..1000 {
                    let t = s.duration_s * k as f64 / 1000.0;
                    for w in s.wave {
                        assert!(w.at(t, s.duration_s).abs() <= 1.0 + 1e-12, "{} {t}", s.name);
                    }
                }
            }
        }
    }
}

/// A bus that keeps every frame it hears and sends, with the time, into
/// storage reserved before the test (no allocation while it runs), for
/// the test's candump log.
pub struct RecordingBus<B> {
    inner: B,
    frames: Vec<(f64, can_proto::Frame)>,
    dropped: u64,
    clock: fn() -> f64,
}

impl<B: can_bus::Bus> RecordingBus<B> {
    /// Records up to `capacity` frames, stamped by `clock` (s).
    pub fn new(inner: B, capacity: usize, clock: fn() -> f64) -> RecordingBus<B> {
        RecordingBus { inner, frames: Vec::with_capacity(capacity), dropped: 0, clock }
    }

    fn keep(&mut self, f: &can_proto::Frame) {
        if self.frames.len() < self.frames.capacity() {
            self.frames.push(((self.clock)(), *f));
        } else {
            self.dropped += 1;
        }
    }

    /// The record as candump log text, and how many frames did not fit.
    pub fn log(&self, interface: &str) -> (String, u64) {
        use std::fmt::Write;
        let mut s = String::with_capacity(self.frames.len() * 40);
        for (t, f) in &self.frames {
            let _ = can_proto::log::write_line(&mut s, *t, interface, f);
            let _ = writeln!(s);
        }
        (s, self.dropped)
    }
}

impl<B: can_bus::Bus> can_bus::Bus for RecordingBus<B> {
    fn try_recv(&mut self) -> Result<Option<can_bus::Received>, can_bus::RecvError> {
        let r = self.inner.try_recv()?;
        if let Some(can_bus::Received::Frame(f)) = &r {
            self.keep(f);
        }
        Ok(r)
    }

    fn try_send(&mut self, frame: &can_proto::Frame) -> Result<(), can_bus::SendError> {
        self.inner.try_send(frame)?;
        self.keep(frame);
        Ok(())
    }
}

/// The wall clock, s since the epoch (candump's timestamps).
pub fn wall_clock_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// What a test run on a bus reports as it goes (sent from the cycle's
/// thread through a bounded channel, never blocking it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress {
    /// Segment `n` of the program has begun, `t_s` into it.
    Segment {
        /// The segment.
        n: usize,
        /// Time into the program, s.
        t_s: f64,
    },
    /// It ended.
    Finished(Phase),
}

/// Runs the test on a bus with the daemon's configuration, paced on
/// absolute deadlines of the cycle's period: the scan cycle (supervisor
/// active) with the program's voltages, then half a second at rest.
/// Returns the bus record and how it ended.
pub fn run_on_bus<B: can_bus::Bus>(
    cfg: &epwd::service::DaemonConfig,
    bus: B,
    stage: Stage,
    limits: Limits,
    progress: std::sync::mpsc::SyncSender<Progress>,
) -> (RecordingBus<B>, Phase) {
    let mut cycle = cfg.scan_cycle();
    let mut c = Commission::new(stage, limits, cfg.params.wheel_radius_m, cfg.params.track_width_m);
    let dt = cfg.cycle.period_s();
    let total_s = c.duration_s() + limits.ready_timeout_s + 2.0;
    // A 1 kHz bus carries about 3000 frames/s.
    let mut bus = RecordingBus::new(bus, (total_s * 6000.0) as usize, wall_clock_s);
    let period_ns = (cfg.cycle.period_ms * 1e6).round() as i64;
    let mut grid = epw_rt::Grid::new(period_ns, 0);
    let mut k = 0u64;
    let mut last_seg = None;
    let mut after = 0usize;
    loop {
        epw_rt::sleep_until_ns(grid.deadline_ns());
        let now_s = k as f64 * cfg.cycle.period_ms * 1e-3;
        let timing = epw_cycle::cycle::TimingInput { deadline_wall_ns: Some(grid.deadline_wall_ns()), ..Default::default() };
        let out = cycle.step(&mut bus, now_s, timing);
        let stick = cycle.image().joystick.map(|(j, _)| (j.x, j.y)).unwrap_or((0.0, 0.0));
        let v = c.step(&out, stick, dt);
        cycle.set_source(ControlSource::from_test(v));
        if let Phase::Running(n) = c.phase()
            && last_seg != Some(n)
        {
            last_seg = Some(n);
            let _ = progress.try_send(Progress::Segment { n, t_s: c.elapsed_s() });
        }
        if c.finished() {
            after += 1;
            if after == 1 {
                let _ = progress.try_send(Progress::Finished(c.phase()));
            }
            if after as f64 * dt > 0.5 {
                break;
            }
        }
        let now = epw_rt::monotonic_ns();
        let next = grid.deadline_ns() + period_ns;
        let steps = if now > next { (now - next) / period_ns + 2 } else { 1 };
        grid.advance(steps);
        k += steps as u64;
    }
    // The zero command, bridges off.
    cycle.send_final_zero(&mut bus, 10, std::time::Duration::from_millis(1));
    (bus, c.phase())
}
