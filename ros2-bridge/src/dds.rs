//! The ROS 2 side: one node (`/epw/epw_ros2`) on a DDS domain through
//! `ros2-client` over RustDDS, in a thread of its own. It hands the
//! samples it takes to the bridge's loop over a channel and publishes what
//! the loop hands it; nothing of DDS reaches the CAN side, and nothing of
//! it is in epwd.
//!
//! Topics, types and QoS (docs/ros2.md): subscriptions are best-effort,
//! volatile, keep-last 10, which matches any publisher (a reliable
//! subscription would not match a best-effort one); publications are
//! ROS 2's defaults (reliable, volatile, keep-last 10; `/tf` 100 as tf2's),
//! and never wait for a slow subscriber (a full window drops the sample,
//! counted).

use crate::core::{RosIn, RosOut};
use crate::msgs;
use anyhow::{Context as _, Result, anyhow};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::thread::JoinHandle;
use std::time::Duration;

/// The topics, by name and ROS 2 type.
pub const TOPICS: [(&str, &str, &str); 7] = [
    ("cmd_vel", "geometry_msgs", "Twist"),
    ("speed_scale", "std_msgs", "Float32"),
    ("odom", "nav_msgs", "Odometry"),
    ("tf", "tf2_msgs", "TFMessage"),
    ("joint_states", "sensor_msgs", "JointState"),
    ("battery_state", "sensor_msgs", "BatteryState"),
    ("diagnostics", "diagnostic_msgs", "DiagnosticArray"),
];

/// What the node counted.
#[derive(Debug, Default)]
pub struct NodeCounters {
    /// Samples taken from the subscriptions.
    pub taken: AtomicU64,
    /// Samples that failed to deserialise.
    pub take_errors: AtomicU64,
    /// Messages published.
    pub published: AtomicU64,
    /// Publications refused (a full window, a closed writer).
    pub publish_errors: AtomicU64,
}

/// The running node: send it messages, read what it took.
pub struct Ros2Node {
    /// To publish.
    pub out: Sender<RosOut>,
    /// What the subscriptions took.
    pub input: Receiver<RosIn>,
    /// Its counters.
    pub counters: Arc<NodeCounters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Ros2Node {
    /// Starts the node on `domain_id`.
    pub fn start(domain_id: u16) -> Result<Ros2Node> {
        let (out_tx, out_rx) = channel::<RosOut>();
        let (in_tx, in_rx) = channel::<RosIn>();
        let counters = Arc::new(NodeCounters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = channel::<Result<()>>();
        let (c, s) = (counters.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("ros2".into())
            .spawn(move || {
                if let Err(e) = run(domain_id, out_rx, in_tx, &c, &s, &ready_tx) {
                    let _ = ready_tx.send(Err(e));
                }
            })
            .context("cannot start the ROS 2 thread")?;
        match ready_rx.recv_timeout(Duration::from_secs(20)) {
            Ok(Ok(())) => Ok(Ros2Node { out: out_tx, input: in_rx, counters, stop, thread: Some(thread) }),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(anyhow!("the ROS 2 node did not start within 20 s")),
        }
    }
}

impl Drop for Ros2Node {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn topic(node: &mut ros2_client::Node, i: usize, qos: &QosProfile) -> Result<ros2_client::dds::rustdds::Topic> {
    let (name, pkg, ty) = TOPICS[i];
    node.create_topic(&Name::new("/", name).map_err(|e| anyhow!("{name}: {e:?}"))?, MessageTypeName::new(pkg, ty), qos)
        .map_err(|e| anyhow!("topic /{name}: {e:?}"))
}

fn run(
    domain_id: u16,
    out: Receiver<RosOut>,
    input: Sender<RosIn>,
    c: &NodeCounters,
    stop: &AtomicBool,
    ready: &Sender<Result<()>>,
) -> Result<()> {
    let context = Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(|e| anyhow!("DDS participant: {e:?}"))?;
    let name = NodeName::new("/epw", "epw_ros2").map_err(|e| anyhow!("{e:?}"))?;
    let mut node = context.new_node(name, NodeOptions::new().enable_rosout(false)).map_err(|e| anyhow!("ROS 2 node: {e:?}"))?;
    let sub_qos = QosProfile::subscription_default().history(History::KeepLast { depth: 10 }).durability(Durability::Volatile);
    let pub_qos = QosProfile::publisher_default().reliability_reliable(WhenFull::Fail).history(History::KeepLast { depth: 10 });
    let tf_qos = pub_qos.clone().history(History::KeepLast { depth: 100 });
    let t_cmd = topic(&mut node, 0, &sub_qos)?;
    let t_scale = topic(&mut node, 1, &sub_qos)?;
    let cmd_vel = node.create_subscription::<msgs::Twist>(&t_cmd, None).map_err(|e| anyhow!("/cmd_vel: {e:?}"))?;
    let speed_scale = node.create_subscription::<msgs::Float32>(&t_scale, None).map_err(|e| anyhow!("/speed_scale: {e:?}"))?;
    let t_odom = topic(&mut node, 2, &pub_qos)?;
    let t_tf = topic(&mut node, 3, &tf_qos)?;
    let t_js = topic(&mut node, 4, &pub_qos)?;
    let t_bat = topic(&mut node, 5, &pub_qos)?;
    let t_diag = topic(&mut node, 6, &pub_qos)?;
    let p_odom = node.create_publisher::<msgs::Odometry>(&t_odom, None).map_err(|e| anyhow!("/odom: {e:?}"))?;
    let p_tf = node.create_publisher::<msgs::TfMessage>(&t_tf, None).map_err(|e| anyhow!("/tf: {e:?}"))?;
    let p_js = node.create_publisher::<msgs::JointState>(&t_js, None).map_err(|e| anyhow!("/joint_states: {e:?}"))?;
    let p_bat = node.create_publisher::<msgs::BatteryState>(&t_bat, None).map_err(|e| anyhow!("/battery_state: {e:?}"))?;
    let p_diag = node.create_publisher::<msgs::DiagnosticArray>(&t_diag, None).map_err(|e| anyhow!("/diagnostics: {e:?}"))?;
    let _ = ready.send(Ok(()));
    let count = |r: bool| {
        if r {
            c.published.fetch_add(1, Ordering::Relaxed);
        } else {
            c.publish_errors.fetch_add(1, Ordering::Relaxed);
        }
    };
    while !stop.load(Ordering::Relaxed) {
        // Publish what the loop handed over (waiting at most 1 ms for it),
        // then take what came in.
        match out.recv_timeout(Duration::from_millis(1)) {
            Ok(m) => {
                let mut next = Some(m);
                while let Some(m) = next {
                    count(match m {
                        RosOut::Odom(m) => p_odom.publish(*m).is_ok(),
                        RosOut::Tf(m) => p_tf.publish(m).is_ok(),
                        RosOut::JointStates(m) => p_js.publish(m).is_ok(),
                        RosOut::Battery(m) => p_bat.publish(m).is_ok(),
                        RosOut::Diagnostics(m) => p_diag.publish(m).is_ok(),
                    });
                    next = out.try_recv().ok();
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        loop {
            match cmd_vel.take() {
                Ok(Some((t, _))) => {
                    c.taken.fetch_add(1, Ordering::Relaxed);
                    if input.send(RosIn::CmdVel(t)).is_err() {
                        return Ok(());
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    c.take_errors.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            }
        }
        loop {
            match speed_scale.take() {
                Ok(Some((s, _))) => {
                    c.taken.fetch_add(1, Ordering::Relaxed);
                    if input.send(RosIn::SpeedScale(s.data)).is_err() {
                        return Ok(());
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    c.take_errors.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            }
        }
    }
    Ok(())
}
