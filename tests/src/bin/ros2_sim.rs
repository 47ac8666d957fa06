//! `ros2_sim`: the ROS 2 bridge against the lockstep simulator, paced on
//! the wall clock, for `tests/tests/ros2.rs`: epwd's very scan cycle and
//! the plant emulator on the in-memory bus, the bridge's core on a third
//! endpoint, and its ROS 2 node on a DDS domain for a peer no one here
//! wrote (Cyclone DDS) to drive.
//!
//! The script, on simulated time from the first AutonomyCommand the bridge
//! sends (`T0`, the peer's first /cmd_vel): the user presses the autonomy
//! button at T0 + 0.2 s; pulls the stick back at T0 + 16 s for a second
//! (the preemption) and presses again at T0 + 20 s; the run ends 2.5 s
//! after the last command (the peer's publisher killed). What it measured
//! goes to `--out` as JSON: the truth every 20 ms, the hand-over, the
//! following, the preemption's cycle and the stop after the last command.

use anyhow::{Context, Result, bail};
use can_proto::SupervisorState;
use epw_control::{ControllerKind, ShaperLimits};
use epw_cycle::cycle::CycleConfig;
use epw_cycle::profiles::ProfileSet;
use epw_plant::{PlantCommand, PlantConfig};
use epw_ros2::dds::Ros2Node;
use epw_ros2::{BridgeConfig, BridgeCore};
use epw_tools::sim::{DaemonSetup, Lockstep, Scenario};
use serde_json::json;
use std::time::{Duration, Instant};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let out = arg("--out").context("--out FILE")?;
    let domain: u16 = arg("--domain").map_or(Ok(0), |d| d.parse()).context("--domain N")?;
    let max_s: f64 = arg("--max-s").map_or(Ok(120.0), |d| d.parse()).context("--max-s S")?;

    let s = Scenario::parse("duration_s = 600.0\n").map_err(|e| anyhow::anyhow!("{e}"))?;
    let set = ProfileSet::single(ShaperLimits::default()).with_autonomy(0, true);
    let setup = DaemonSetup::from_cycle(CycleConfig { controller: ControllerKind::ClfObserver, ..CycleConfig::default() });
    let mut ls = Lockstep::with_setup(&s, setup.with_profiles(set), PlantConfig::default()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut bus = ls.hub.endpoint();
    let node = Ros2Node::start(domain)?;
    let mut core = BridgeCore::new(BridgeConfig::default());
    eprintln!("ros2_sim: the bridge is on domain {domain}; waiting for /cmd_vel");

    let wall = Instant::now();
    let mut t0: Option<f64> = None;
    let mut last_cmd_s = f64::NAN;
    let mut cmds_seen = 0u64;
    let mut truth = Vec::new();
    let mut engaged_at = None;
    let mut reached_at = None;
    let mut preempt = None;
    let mut was_engaged = false;
    let mut pressed = [false; 2];
    let mut stick_back = [false; 2];
    let mut stop_begin = None;
    let mut rest_at = None;
    let mut travelled_m = 0.0;
    let mut last_pos = [0.0; 2];
    let mut joystick_heard_back = false;
    loop {
        let wall_s = wall.elapsed().as_secs_f64();
        if wall_s > max_s {
            bail!("no end after {max_s} s (T0 {t0:?}, {cmds_seen} commands)");
        }
        while ls.t_s <= wall_s {
            let x = ls.step();
            let t = x.plant.t_s;
            epw_ros2::run::pass(&mut core, &mut bus, &node.input, &node.out, t, 512);
            if core.counters().autonomy_frames > cmds_seen {
                cmds_seen = core.counters().autonomy_frames;
                last_cmd_s = t;
                t0.get_or_insert(t);
            }
            let p = x.plant.pos_m;
            travelled_m += (p[0] - last_pos[0]).hypot(p[1] - last_pos[1]);
            last_pos = [p[0], p[1]];
            if ((t * 1000.0).round() as u64).is_multiple_of(20) {
                let (ox, oy, oyaw) = core.pose();
                truth.push(json!([t, p[0], p[1], x.plant.heading_rad, travelled_m, ox, oy, oyaw, x.plant.v_m_s]));
            }
            let engaged = x.daemon.autonomy.engaged;
            if engaged && !was_engaged && engaged_at.is_none() {
                engaged_at = Some(t);
            }
            if engaged_at.is_some() && reached_at.is_none() && x.plant.v_m_s >= 0.49 {
                reached_at = Some(t);
            }
            // The preemption: the first cycle whose image holds the stick
            // pulled back.
            if stick_back[0] && !joystick_heard_back && ls.cycle.image().joystick.is_some_and(|(j, _)| j.y < -0.05) {
                joystick_heard_back = true;
                let accel: f64 = x.daemon.reference.domega_rad_s2.iter().sum();
                preempt = Some(json!({"t_s": t, "was_engaged": was_engaged, "engaged": engaged, "reference_accel": accel}));
            }
            was_engaged = engaged;
            if let Some(t0) = t0 {
                let since = t - t0;
                if since >= 0.2 && !pressed[0] {
                    pressed[0] = true;
                    ls.plant.apply(PlantCommand::AutonomyButton { duration_ms: 100.0 }).map_err(anyhow::Error::msg)?;
                }
                if since >= 16.0 && !stick_back[0] {
                    stick_back[0] = true;
                    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: -0.3 }).map_err(anyhow::Error::msg)?;
                }
                if since >= 17.0 && !stick_back[1] {
                    stick_back[1] = true;
                    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).map_err(anyhow::Error::msg)?;
                }
                if since >= 20.0 && !pressed[1] {
                    pressed[1] = true;
                    ls.plant.apply(PlantCommand::AutonomyButton { duration_ms: 100.0 }).map_err(anyhow::Error::msg)?;
                }
                // After the last command: when the reference begins to
                // fall, and when the chair is at rest.
                if pressed[1] && t - last_cmd_s > 0.0 {
                    if stop_begin.is_none() && t - last_cmd_s > 0.05 && x.daemon.reference.domega_rad_s2.iter().sum::<f64>() < 0.0 {
                        stop_begin = Some(t);
                    }
                    if stop_begin.is_some() && rest_at.is_none() && x.plant.v_m_s.abs() < 0.005 {
                        rest_at = Some(t);
                    }
                }
                if pressed[1] && t - last_cmd_s > 2.5 {
                    let c = ls.cycle.counters();
                    let b = core.counters();
                    let report = json!({
                        "t0_s": t0,
                        "engaged_at_s": engaged_at,
                        "reached_0_49_at_s": reached_at,
                        "preempt": preempt,
                        "last_command_s": last_cmd_s,
                        "stop_begin_s": stop_begin,
                        "rest_at_s": rest_at,
                        "state": format!("{:?}", ls.cycle.supervisor().state()),
                        "ready": ls.cycle.supervisor().state() == SupervisorState::Ready,
                        "epwd": {"valid_autonomy": c.valid_autonomy, "valid_speed_scale": c.valid_speed_scale,
                                 "engaged": c.autonomy_engaged, "preempted": c.autonomy_preempted, "stale": c.autonomy_stale,
                                 "refused": c.autonomy_refused, "rejected": c.rejected()},
                        "bridge": {"autonomy_frames": b.autonomy_frames, "speed_scale_frames": b.speed_scale_frames,
                                   "rejected": b.rejected, "counter_errors": b.counter_errors,
                                   "odometry_implausible": b.odometry_implausible, "ros_out": b.ros_out},
                        "node": {"taken": node.counters.taken.load(std::sync::atomic::Ordering::Relaxed),
                                 "take_errors": node.counters.take_errors.load(std::sync::atomic::Ordering::Relaxed),
                                 "published": node.counters.published.load(std::sync::atomic::Ordering::Relaxed),
                                 "publish_errors": node.counters.publish_errors.load(std::sync::atomic::Ordering::Relaxed)},
                        "truth": truth,
                    });
                    std::fs::write(&out, report.to_string()).with_context(|| format!("cannot write {out}"))?;
                    eprintln!("ros2_sim: done at {t:.3} s, {cmds_seen} commands");
                    return Ok(());
                }
            }
        }
        std::thread::sleep(Duration::from_micros(500));
    }
}
