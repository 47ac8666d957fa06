//! `epw-ros2`: the ROS 2 bridge on a CAN interface (docs/ros2.md).

use anyhow::{Context, Result};
use can_bus::{SocketCanBus, SocketOptions};
use clap::Parser;
use epw_ros2::dds::Ros2Node;
use epw_ros2::{BridgeConfig, BridgeCore};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The ROS 2 bridge: /cmd_vel and /speed_scale onto the chair's bus, its
/// odometry and status onto ROS 2.
#[derive(Debug, Parser)]
#[command(name = "epw-ros2", version)]
struct Args {
    /// The CAN interface.
    #[arg(long, default_value = "can0")]
    can: String,
    /// The DDS domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain: Option<u16>,
    /// Stop after this many seconds (0: run until SIGTERM or SIGINT).
    #[arg(long, default_value_t = 0.0)]
    duration_s: f64,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

fn main() -> Result<()> {
    let args = Args::parse();
    // SAFETY: installing an async-signal-safe handler (an atomic store).
    unsafe {
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
    }
    let ids = can_proto::defs::consumed_by(&[can_proto::defs::Node::Ros2Bridge]).map(|m| m.id).collect();
    let mut bus = SocketCanBus::open(&args.can, &SocketOptions { receive_ids: ids, error_frames: false })
        .with_context(|| format!("cannot open CAN interface {}", args.can))?;
    let domain = match args.domain {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) => v.parse().with_context(|| format!("ROS_DOMAIN_ID={v:?} is not a domain number (0-232)"))?,
            Err(_) => 0,
        },
    };
    anyhow::ensure!(domain <= 232, "the DDS domain must be 0-232 (got {domain})");
    let node = Ros2Node::start(domain)?;
    let mut core = BridgeCore::new(BridgeConfig::default());
    eprintln!("epw-ros2: {} on domain {domain}", args.can);
    let start = std::time::Instant::now();
    while !STOP.load(Ordering::Relaxed) && (args.duration_s <= 0.0 || start.elapsed().as_secs_f64() < args.duration_s) {
        let now_s = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
        epw_ros2::run::pass(&mut core, &mut bus, &node.input, &node.out, now_s, 256);
        std::thread::sleep(Duration::from_millis(1));
    }
    let c = core.counters();
    eprintln!(
        "epw-ros2: {} frames in ({} rejected, {} counter errors), {} commands and {} speed scales out, {} ROS 2 messages",
        c.frames_rx, c.rejected, c.counter_errors, c.autonomy_frames, c.speed_scale_frames, c.ros_out
    );
    Ok(())
}
