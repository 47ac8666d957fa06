//! The bridge's logic, a pure step (as the scan cycle is): frames in, ROS 2
//! messages out; ROS 2 samples in, frames out. No clock (the caller passes
//! the time), no DDS, no socket, so the same code runs on a real bus, on
//! the in-memory bus against the lockstep simulator, and in unit tests.
//!
//! What it decides, and nothing more: the bridge does not judge staleness
//! or arbitrate (epwd does, on its side of the bus, where the safety is).
//! Each `/cmd_vel` sample goes out once as an AutonomyCommand, each
//! `/speed_scale` sample once as a SpeedScale, at most one of each per
//! 20 ms (the newest); a sample that cannot be a command (not finite) is
//! refused and counted, never sent.

use crate::msgs::{self, Header, Time};
use can_proto::e2e::AliveCounter;
use can_proto::{
    AliveChecker, AutonomyCommand, BatteryLevel, DaemonStatus, DecodeError, DriveSupply, Frame, Heartbeat, Message, MotorFeedback,
    NmtState, ODOMETRY_WRAP_M, OdometryPose, OdometryTwist, SpeedScale, SupervisorState, defs,
};

/// What the bridge is set up with.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    /// Encoder counts per wheel revolution (the contract's unless the chair
    /// says otherwise).
    pub counts_per_rev: u32,
    /// The odometry's fixed frame.
    pub odom_frame: String,
    /// The chair's frame.
    pub base_frame: String,
    /// The wheels' joints `[R, L]`.
    pub joint_names: [String; 2],
    /// How often `/battery_state` and `/diagnostics` go out, s.
    pub slow_period_s: f64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            counts_per_rev: defs::COUNTS_PER_REV,
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            joint_names: ["wheel_right_joint".into(), "wheel_left_joint".into()],
            slow_period_s: 1.0,
        }
    }
}

/// A ROS 2 sample for the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RosIn {
    /// `/cmd_vel`.
    CmdVel(msgs::Twist),
    /// `/speed_scale`.
    SpeedScale(f32),
}

/// A ROS 2 message from the bus.
#[derive(Debug, Clone, PartialEq)]
pub enum RosOut {
    /// `/odom`.
    Odom(Box<msgs::Odometry>),
    /// `/tf`: `odom → base_link`.
    Tf(msgs::TfMessage),
    /// `/joint_states`.
    JointStates(msgs::JointState),
    /// `/battery_state`.
    Battery(msgs::BatteryState),
    /// `/diagnostics`.
    Diagnostics(msgs::DiagnosticArray),
}

/// What the bridge has counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BridgeCounters {
    /// Frames handed in.
    pub frames_rx: u64,
    /// Frames of the contract this bridge does not consume.
    pub ignored: u64,
    /// Frames refused: wrong length, CRC, a value out of range.
    pub rejected: u64,
    /// Frames refused by their alive counter (repeated, invalid).
    pub counter_errors: u64,
    /// Odometry poses refused as an implausible step.
    pub odometry_implausible: u64,
    /// `/cmd_vel` samples refused (not finite).
    pub cmd_vel_refused: u64,
    /// `/speed_scale` samples refused (not finite).
    pub speed_scale_refused: u64,
    /// `/cmd_vel` samples replaced by a newer one before their slot.
    pub cmd_vel_merged: u64,
    /// AutonomyCommand frames sent.
    pub autonomy_frames: u64,
    /// SpeedScale frames sent.
    pub speed_scale_frames: u64,
    /// ROS 2 messages made.
    pub ros_out: u64,
}

/// The most a pose may move between two odometry frames and be believed,
/// m (20 ms at 50 m/s).
const MAX_POSE_STEP_M: f64 = 1.0;
/// Consecutive implausible poses after which the pose is re-anchored (epwd
/// restarted: its odometry began again at zero).
const REANCHOR_AFTER: u32 = 5;
/// The bus contract's slot for each of the bridge's messages, s.
const SLOT_S: f64 = defs::AUTONOMY_COMMAND.cycle_ms as f64 * 1e-3;
/// Heartbeat period, s.
const HEARTBEAT_S: f64 = 0.1;
/// DaemonStatus older than this: epwd is silent, s.
const STATUS_STALE_S: f64 = 0.5;

/// One protected stream's newest value, its arrival and its checker.
#[derive(Debug, Clone, Copy)]
struct Stream<T> {
    last: Option<(T, f64)>,
    checker: AliveChecker,
}

impl<T> Default for Stream<T> {
    fn default() -> Self {
        Stream { last: None, checker: AliveChecker::default() }
    }
}

/// The bridge.
#[derive(Debug, Clone)]
pub struct BridgeCore {
    cfg: BridgeConfig,
    counters: BridgeCounters,
    feedback: [Stream<MotorFeedback>; 2],
    supply: [Stream<DriveSupply>; 2],
    status: Stream<DaemonStatus>,
    twist: Stream<OdometryTwist>,
    /// The pose as the bus has it (wrapped), the unwrapped one, and the
    /// implausible ones in a row.
    pose_raw: Option<OdometryPose>,
    pose: (f64, f64, f64),
    implausible_run: u32,
    /// Each wheel's unwrapped angle, rad, from its last counts.
    wheel_rad: [Option<(u32, f64)>; 2],
    /// The angles and time of the last /joint_states.
    last_joints: Option<([f64; 2], f64)>,
    pending_cmd: Option<(f64, f64)>,
    pending_scale: Option<f64>,
    next_cmd_slot_s: f64,
    next_scale_slot_s: f64,
    next_heartbeat_s: f64,
    next_slow_s: f64,
    booted: bool,
    cmd_counter: AliveCounter,
    scale_counter: AliveCounter,
}

impl BridgeCore {
    /// A bridge that has heard nothing yet.
    pub fn new(cfg: BridgeConfig) -> BridgeCore {
        BridgeCore {
            cfg,
            counters: BridgeCounters::default(),
            feedback: [Stream::default(), Stream::default()],
            supply: [Stream::default(), Stream::default()],
            status: Stream::default(),
            twist: Stream::default(),
            pose_raw: None,
            pose: (0.0, 0.0, 0.0),
            implausible_run: 0,
            wheel_rad: [None; 2],
            last_joints: None,
            pending_cmd: None,
            pending_scale: None,
            next_cmd_slot_s: f64::NEG_INFINITY,
            next_scale_slot_s: f64::NEG_INFINITY,
            next_heartbeat_s: f64::NEG_INFINITY,
            next_slow_s: f64::NEG_INFINITY,
            booted: false,
            cmd_counter: AliveCounter::default(),
            scale_counter: AliveCounter::default(),
        }
    }

    /// What it has counted.
    pub fn counters(&self) -> &BridgeCounters {
        &self.counters
    }

    /// The odometry pose `(x m, y m, yaw rad)`, unwrapped.
    pub fn pose(&self) -> (f64, f64, f64) {
        self.pose
    }

    /// The newest DaemonStatus.
    pub fn daemon_status(&self) -> Option<DaemonStatus> {
        self.status.last.map(|(s, _)| s)
    }

    /// A ROS 2 sample, at `now_s`.
    pub fn on_ros(&mut self, m: RosIn) {
        match m {
            RosIn::CmdVel(t) => {
                let (v, w) = (t.linear.x, t.angular.z);
                if !(v.is_finite() && w.is_finite()) {
                    self.counters.cmd_vel_refused += 1;
                    return;
                }
                if self.pending_cmd.replace((v, w)).is_some() {
                    self.counters.cmd_vel_merged += 1;
                }
            }
            RosIn::SpeedScale(s) => {
                if !s.is_finite() {
                    self.counters.speed_scale_refused += 1;
                    return;
                }
                // Only ever lowers: below 0 is a stop, above 1 unchanged.
                self.pending_scale = Some((s as f64).clamp(0.0, 1.0));
            }
        }
    }

    /// The frames due at `now_s`: the pending command and scale in their
    /// slots, the heartbeat; and `/battery_state`, `/diagnostics` when due.
    pub fn tick(&mut self, now_s: f64, send: &mut impl FnMut(Frame), out: &mut impl FnMut(RosOut)) {
        if let Some((v, w)) = self.pending_cmd
            && now_s >= self.next_cmd_slot_s
        {
            self.pending_cmd = None;
            self.next_cmd_slot_s = now_s + SLOT_S;
            let f = AutonomyCommand { counter: self.cmd_counter.next_value(), linear_m_s: v, yaw_rate_rad_s: w };
            send(f.encode());
            self.counters.autonomy_frames += 1;
        }
        if let Some(s) = self.pending_scale
            && now_s >= self.next_scale_slot_s
        {
            self.pending_scale = None;
            self.next_scale_slot_s = now_s + SLOT_S;
            send(SpeedScale { counter: self.scale_counter.next_value(), scale: s }.encode());
            self.counters.speed_scale_frames += 1;
        }
        if now_s >= self.next_heartbeat_s {
            self.next_heartbeat_s = now_s + HEARTBEAT_S;
            let state = if self.booted { NmtState::Operational } else { NmtState::BootUp };
            self.booted = true;
            send(Heartbeat { node: defs::Node::Ros2Bridge, state }.encode());
        }
        if now_s >= self.next_slow_s {
            self.next_slow_s = now_s + self.cfg.slow_period_s;
            self.counters.ros_out += 2;
            out(RosOut::Battery(self.battery_state(now_s)));
            out(RosOut::Diagnostics(self.diagnostics(now_s)));
        }
    }

    /// A frame from the bus at `now_s`; the ROS 2 messages it completes to
    /// `out`.
    pub fn on_frame(&mut self, frame: &Frame, now_s: f64, out: &mut impl FnMut(RosOut)) {
        self.counters.frames_rx += 1;
        let m = match Message::decode(frame) {
            Ok(m) => m,
            Err(DecodeError::UnknownId(_)) => {
                self.counters.ignored += 1;
                return;
            }
            Err(_) => {
                self.counters.rejected += 1;
                return;
            }
        };
        match m {
            Message::MotorFeedback(f) => {
                let w = f.side.index();
                if self.accept_counter(f.counter, |b| &mut b.feedback[w].checker) {
                    self.feedback[w].last = Some((f, now_s));
                    self.unwrap_wheel(w, f.position_counts);
                }
            }
            Message::DriveSupply(s) => {
                let w = s.side.index();
                if self.accept_counter(s.counter, |b| &mut b.supply[w].checker) {
                    self.supply[w].last = Some((s, now_s));
                }
            }
            Message::DaemonStatus(s) => {
                if self.accept_counter(s.counter, |b| &mut b.status.checker) {
                    self.status.last = Some((s, now_s));
                }
            }
            Message::OdometryPose(p) => self.on_pose(p),
            Message::OdometryTwist(t) => {
                if self.accept_counter(t.counter, |b| &mut b.twist.checker) {
                    self.twist.last = Some((t, now_s));
                    self.counters.ros_out += 3;
                    let stamp = Time::from_s(now_s);
                    out(RosOut::Odom(Box::new(self.odometry(stamp, &t))));
                    out(RosOut::Tf(self.tf(stamp)));
                    out(RosOut::JointStates(self.joint_states(stamp, now_s)));
                }
            }
            _ => self.counters.ignored += 1,
        }
    }

    fn accept_counter(&mut self, counter: u8, checker: impl Fn(&mut BridgeCore) -> &mut AliveChecker) -> bool {
        let ok = checker(self).check(counter).usable();
        if !ok {
            self.counters.counter_errors += 1;
        }
        ok
    }

    /// The pose unwrapped across the signal's span; a step beyond
    /// `MAX_POSE_STEP_M` is refused, and after `REANCHOR_AFTER` in a row the
    /// pose starts again from the frame's.
    fn on_pose(&mut self, p: OdometryPose) {
        let wrap = |d: f64| d - ODOMETRY_WRAP_M * (d / ODOMETRY_WRAP_M).round();
        let Some(prev) = self.pose_raw else {
            self.pose_raw = Some(p);
            self.pose = (p.x_m, p.y_m, p.heading_rad);
            return;
        };
        let (dx, dy) = (wrap(p.x_m - prev.x_m), wrap(p.y_m - prev.y_m));
        if dx.hypot(dy) > MAX_POSE_STEP_M {
            self.counters.odometry_implausible += 1;
            self.implausible_run += 1;
            if self.implausible_run >= REANCHOR_AFTER {
                self.implausible_run = 0;
                self.pose_raw = Some(p);
                self.pose = (p.x_m, p.y_m, p.heading_rad);
            }
            return;
        }
        self.implausible_run = 0;
        let dyaw = can_proto::messages::wrap_pi(p.heading_rad - prev.heading_rad);
        self.pose = (self.pose.0 + dx, self.pose.1 + dy, self.pose.2 + dyaw);
        self.pose_raw = Some(p);
    }

    fn unwrap_wheel(&mut self, w: usize, counts: u32) {
        let per_count = std::f64::consts::TAU / self.cfg.counts_per_rev.max(1) as f64;
        self.wheel_rad[w] = Some(match self.wheel_rad[w] {
            None => (counts, counts as f64 * per_count),
            Some((last, rad)) => (counts, rad + counts.wrapping_sub(last) as i32 as f64 * per_count),
        });
    }

    fn header(&self, stamp: Time, frame: &str) -> Header {
        Header { stamp, frame_id: frame.to_string() }
    }

    fn odometry(&self, stamp: Time, t: &OdometryTwist) -> msgs::Odometry {
        let (x, y, yaw) = self.pose;
        msgs::Odometry {
            header: self.header(stamp, &self.cfg.odom_frame),
            child_frame_id: self.cfg.base_frame.clone(),
            pose: msgs::PoseWithCovariance {
                pose: msgs::Pose { position: msgs::Vector3 { x, y, z: 0.0 }, orientation: msgs::Quaternion::from_yaw(yaw) },
                // Wheel odometry: planar, its error grows with the distance
                // (docs/ros2.md); z, roll and pitch are not estimated.
                covariance: msgs::Covariance::diagonal([1e-4, 1e-4, 1e6, 1e6, 1e6, 1e-3]),
            },
            twist: msgs::TwistWithCovariance {
                twist: msgs::Twist {
                    linear: msgs::Vector3 { x: t.linear_m_s, y: 0.0, z: 0.0 },
                    angular: msgs::Vector3 { x: 0.0, y: 0.0, z: t.yaw_rate_rad_s },
                },
                covariance: msgs::Covariance::diagonal([1e-4, 1e-6, 1e6, 1e6, 1e6, 1e-3]),
            },
        }
    }

    fn tf(&self, stamp: Time) -> msgs::TfMessage {
        let (x, y, yaw) = self.pose;
        msgs::TfMessage {
            transforms: vec![msgs::TransformStamped {
                header: self.header(stamp, &self.cfg.odom_frame),
                child_frame_id: self.cfg.base_frame.clone(),
                transform: msgs::Transform { translation: msgs::Vector3 { x, y, z: 0.0 }, rotation: msgs::Quaternion::from_yaw(yaw) },
            }],
        }
    }

    fn joint_states(&mut self, stamp: Time, now_s: f64) -> msgs::JointState {
        let pos = [0, 1].map(|w| self.wheel_rad[w].map_or(f64::NAN, |(_, r)| r));
        let velocity = match self.last_joints {
            Some((p0, t0)) if now_s > t0 => vec![(pos[0] - p0[0]) / (now_s - t0), (pos[1] - p0[1]) / (now_s - t0)],
            _ => vec![0.0, 0.0],
        };
        self.last_joints = Some((pos, now_s));
        msgs::JointState {
            header: self.header(stamp, &self.cfg.base_frame),
            name: self.cfg.joint_names.to_vec(),
            position: pos.to_vec(),
            velocity,
            effort: vec![],
        }
    }

    fn battery_state(&self, now_s: f64) -> msgs::BatteryState {
        use msgs::battery::*;
        let volts: Vec<f64> = self.supply.iter().filter_map(|s| s.last.map(|(m, _)| m.battery_v)).collect();
        let voltage = if volts.is_empty() { f32::NAN } else { (volts.iter().sum::<f64>() / volts.len() as f64) as f32 };
        let status = self.status.last.map(|(s, _)| s);
        let health = match status.map(|s| s.battery) {
            None | Some(BatteryLevel::Unknown) => HEALTH_UNKNOWN,
            Some(BatteryLevel::Normal | BatteryLevel::Derated) => HEALTH_GOOD,
            Some(BatteryLevel::Low | BatteryLevel::Limp) => HEALTH_UNSPEC_FAILURE,
            Some(BatteryLevel::Critical) => HEALTH_DEAD,
        };
        let supply_status = match status {
            Some(s) if s.inhibit.charger => STATUS_CHARGING,
            Some(_) => STATUS_DISCHARGING,
            None => STATUS_UNKNOWN,
        };
        msgs::BatteryState {
            header: self.header(Time::from_s(now_s), &self.cfg.base_frame),
            voltage,
            temperature: f32::NAN,
            current: f32::NAN,
            charge: f32::NAN,
            capacity: f32::NAN,
            design_capacity: f32::NAN,
            percentage: f32::NAN,
            power_supply_status: supply_status,
            power_supply_health: health,
            power_supply_technology: TECHNOLOGY_UNKNOWN,
            present: !volts.is_empty(),
            cell_voltage: vec![],
            cell_temperature: vec![],
            location: "chair".into(),
            serial_number: String::new(),
        }
    }

    fn diagnostics(&self, now_s: f64) -> msgs::DiagnosticArray {
        let kv = |k: &str, v: String| msgs::KeyValue { key: k.into(), value: v };
        let epwd = match self.status.last {
            Some((s, t)) if now_s - t <= STATUS_STALE_S => {
                let level = match s.state {
                    SupervisorState::Ready | SupervisorState::Driving => 0,
                    SupervisorState::Fault => 2,
                    _ => 1,
                };
                let inhibit: Vec<&str> = s.inhibit.names().collect();
                msgs::DiagnosticStatus {
                    level,
                    name: "epwd: supervisor".into(),
                    message: if s.fault == can_proto::FaultCode::None {
                        s.state.name().into()
                    } else {
                        format!("{} ({})", s.state.name(), s.fault.name())
                    },
                    hardware_id: "epw".into(),
                    values: vec![
                        kv("state", s.state.name().into()),
                        kv("fault", s.fault.name().into()),
                        kv("profile", s.profile.to_string()),
                        kv("battery", s.battery.name().into()),
                        kv("inhibit", inhibit.join(",")),
                        kv("beyond_envelope", s.beyond_envelope.to_string()),
                        kv("autonomy_engaged", s.autonomy_engaged.to_string()),
                        kv("attendant_control", s.attendant_control.to_string()),
                    ],
                }
            }
            _ => msgs::DiagnosticStatus {
                level: 3,
                name: "epwd: supervisor".into(),
                message: "no DaemonStatus from epwd".into(),
                hardware_id: "epw".into(),
                values: vec![],
            },
        };
        let c = &self.counters;
        let bridge = msgs::DiagnosticStatus {
            level: if c.rejected + c.counter_errors + c.odometry_implausible > 0 { 1 } else { 0 },
            name: "epw-ros2: bridge".into(),
            message: "bridging".into(),
            hardware_id: "epw".into(),
            values: vec![
                kv("frames_rx", c.frames_rx.to_string()),
                kv("rejected", c.rejected.to_string()),
                kv("counter_errors", c.counter_errors.to_string()),
                kv("odometry_implausible", c.odometry_implausible.to_string()),
                kv("cmd_vel_refused", c.cmd_vel_refused.to_string()),
                kv("autonomy_frames", c.autonomy_frames.to_string()),
                kv("speed_scale_frames", c.speed_scale_frames.to_string()),
            ],
        };
        msgs::DiagnosticArray { header: self.header(Time::from_s(now_s), ""), status: vec![epwd, bridge] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_proto::Side;

    fn twist(v: f64, w: f64) -> RosIn {
        RosIn::CmdVel(msgs::Twist { linear: msgs::Vector3 { x: v, y: 0.0, z: 0.0 }, angular: msgs::Vector3 { x: 0.0, y: 0.0, z: w } })
    }

    fn tick(b: &mut BridgeCore, t: f64) -> (Vec<Frame>, Vec<RosOut>) {
        let (mut f, mut o) = (vec![], vec![]);
        b.tick(t, &mut |x| f.push(x), &mut |x| o.push(x));
        (f, o)
    }

    #[test]
    fn each_cmd_vel_goes_out_once_in_its_slot_and_a_bad_one_never() {
        let mut b = BridgeCore::new(BridgeConfig::default());
        let (f, o) = tick(&mut b, 0.0);
        assert_eq!(f.len(), 1, "the boot-up heartbeat");
        assert_eq!(o.len(), 2, "battery and diagnostics");
        b.on_ros(twist(0.5, 0.1));
        let (f, _) = tick(&mut b, 0.001);
        let cmds: Vec<AutonomyCommand> = f.iter().filter_map(|f| AutonomyCommand::decode(f).ok()).collect();
        assert_eq!(cmds.len(), 1);
        assert_eq!((cmds[0].linear_m_s, cmds[0].yaw_rate_rad_s), (0.5, 0.1));
        // Nothing new: nothing sent (the staleness is epwd's to judge).
        assert!(tick(&mut b, 0.1).0.iter().all(|f| f.id != defs::AUTONOMY_COMMAND.id));
        // Two within a slot: the newest, in the next slot.
        b.on_ros(twist(0.2, 0.0));
        tick(&mut b, 0.2);
        b.on_ros(twist(0.3, 0.0));
        b.on_ros(twist(0.4, 0.0));
        assert!(tick(&mut b, 0.21).0.iter().all(|f| f.id != defs::AUTONOMY_COMMAND.id), "within the slot");
        let f = tick(&mut b, 0.221).0;
        let c = f.iter().find_map(|f| AutonomyCommand::decode(f).ok()).unwrap();
        assert_eq!((c.linear_m_s, b.counters().cmd_vel_merged), (0.4, 1));
        b.on_ros(twist(f64::NAN, 0.0));
        b.on_ros(RosIn::SpeedScale(f32::INFINITY));
        assert!(tick(&mut b, 1.0).0.iter().all(|f| f.id != defs::AUTONOMY_COMMAND.id && f.id != defs::SPEED_SCALE.id));
        assert_eq!((b.counters().cmd_vel_refused, b.counters().speed_scale_refused), (1, 1));
        b.on_ros(RosIn::SpeedScale(1.7));
        let s = tick(&mut b, 1.1).0.iter().find_map(|f| SpeedScale::decode(f).ok()).unwrap();
        assert_eq!(s.scale, 1.0);
        b.on_ros(RosIn::SpeedScale(-0.3));
        let s = tick(&mut b, 1.2).0.iter().find_map(|f| SpeedScale::decode(f).ok()).unwrap();
        assert_eq!(s.scale, 0.0, "below 0 is a stop");
    }

    #[test]
    fn odometry_is_unwrapped_checked_and_published_with_its_frames() {
        let mut b = BridgeCore::new(BridgeConfig::default());
        let mut out = vec![];
        let put = |b: &mut BridgeCore, f: Frame, t: f64, out: &mut Vec<RosOut>| b.on_frame(&f, t, &mut |m| out.push(m));
        let mut k = 0u8;
        let mut twist = |v: f64| {
            k = (k + 1) % 15;
            OdometryTwist { counter: k, linear_m_s: v, yaw_rate_rad_s: 0.0 }.encode()
        };
        // Across the wrap at +8388.608 m.
        let xs = [8388.5, 8388.6, -8388.6 + 0.008, -8388.5];
        for (i, x) in xs.into_iter().enumerate() {
            put(&mut b, OdometryPose { x_m: x, y_m: 1.0, heading_rad: 3.1 }.encode(), i as f64 * 0.02, &mut out);
            put(&mut b, twist(5.0), i as f64 * 0.02, &mut out);
        }
        let (x, y, _) = b.pose();
        assert!((x - (8388.5 + 0.216)).abs() < 1e-6 && (y - 1.0).abs() < 1e-9, "{x}");
        let odoms: Vec<&msgs::Odometry> = out.iter().filter_map(|m| if let RosOut::Odom(o) = m { Some(&**o) } else { None }).collect();
        assert_eq!(odoms.len(), 4);
        assert_eq!((odoms[3].header.frame_id.as_str(), odoms[3].child_frame_id.as_str()), ("odom", "base_link"));
        assert_eq!(odoms[3].twist.twist.linear.x, 5.0);
        assert_eq!(out.iter().filter(|m| matches!(m, RosOut::Tf(_))).count(), 4);
        // A jump: refused, the pose kept; five in a row: re-anchored.
        put(&mut b, OdometryPose { x_m: 0.0, y_m: 0.0, heading_rad: 0.0 }.encode(), 1.0, &mut out);
        assert_eq!((b.counters().odometry_implausible, b.pose().0 > 8000.0), (1, true));
        for _ in 0..4 {
            put(&mut b, OdometryPose { x_m: 0.0, y_m: 0.0, heading_rad: 0.0 }.encode(), 1.0, &mut out);
        }
        assert_eq!(b.pose(), (0.0, 0.0, 0.0), "re-anchored after epwd restarted");
        // A corrupt twist: refused, nothing published.
        let n = out.len();
        let mut bad = twist(1.0);
        bad.data[3] ^= 0x40;
        put(&mut b, bad, 1.1, &mut out);
        assert_eq!((out.len(), b.counters().rejected), (n, 1));
    }

    #[test]
    fn joint_states_battery_and_diagnostics_say_what_the_bus_says() {
        let mut b = BridgeCore::new(BridgeConfig::default());
        let mut out = vec![];
        let cpr = defs::COUNTS_PER_REV;
        for (i, counts) in [u32::MAX - cpr / 4, cpr / 4].into_iter().enumerate() {
            let t = i as f64 * 0.5;
            let fb = |side, c| MotorFeedback { side, counter: i as u8, position_counts: c, current_a: 0.0, flags: Default::default() };
            b.on_frame(&fb(Side::R, counts).encode(), t, &mut |m| out.push(m));
            b.on_frame(&fb(Side::L, 0).encode(), t, &mut |m| out.push(m));
            let tw = OdometryTwist { counter: i as u8, linear_m_s: 0.0, yaw_rate_rad_s: 0.0 };
            b.on_frame(&tw.encode(), t, &mut |m| out.push(m));
        }
        let js: Vec<&msgs::JointState> = out.iter().filter_map(|m| if let RosOut::JointStates(j) = m { Some(j) } else { None }).collect();
        // Half a revolution forward across the counter's wrap, in 0.5 s.
        let turned = js[1].position[0] - js[0].position[0];
        assert!((turned - std::f64::consts::PI).abs() < 1e-4, "{turned}");
        assert!((js[1].velocity[0] - 2.0 * std::f64::consts::PI).abs() < 1e-3);
        assert_eq!(js[1].name, ["wheel_right_joint", "wheel_left_joint"]);
        // Battery and diagnostics: epwd silent first, then its status.
        let (_, o) = tick(&mut b, 2.0);
        let RosOut::Diagnostics(d) = &o[1] else { panic!() };
        assert_eq!(d.status[0].level, 3, "stale");
        let st = DaemonStatus { counter: 1, state: SupervisorState::Driving, battery: BatteryLevel::Limp, ..DaemonStatus::default() };
        b.on_frame(&st.encode(), 2.5, &mut |_| {});
        b.on_frame(&DriveSupply { side: Side::R, counter: 0, battery_v: 23.0 }.encode(), 2.5, &mut |_| {});
        b.on_frame(&DriveSupply { side: Side::L, counter: 0, battery_v: 23.2 }.encode(), 2.5, &mut |_| {});
        let (_, o) = tick(&mut b, 3.0);
        let (RosOut::Battery(bat), RosOut::Diagnostics(d)) = (&o[0], &o[1]) else { panic!() };
        assert!((bat.voltage - 23.1).abs() < 1e-4 && bat.present);
        assert_eq!(
            (bat.power_supply_health, bat.power_supply_status),
            (msgs::battery::HEALTH_UNSPEC_FAILURE, msgs::battery::STATUS_DISCHARGING)
        );
        assert_eq!((d.status[0].level, d.status[0].message.as_str()), (0, "Driving"));
        // A repeated counter is refused.
        b.on_frame(&st.encode(), 3.1, &mut |_| {});
        assert_eq!(b.counters().counter_errors, 1);
    }
}
