//! `ros2_peer`: a scripted ROS 2 peer for the vcan test of the bridge in
//! the guest (`tests/tests/vcan.rs`), where no Python runs: a second DDS
//! participant (ros2-client, as a navigation stack's node would be) that
//! publishes `/cmd_vel` at 20 Hz (`--v` m/s straight) for `--publish-s`,
//! then stops publishing (its writer gone) and listens to `/odom` for
//! `--listen-s` more, then writes what it heard as JSON to `--out`.

use anyhow::{Context as _, Result, anyhow};
use epw_ros2::msgs::{Odometry, Twist, Vector3};
use epw_ros2::ros2_client::qos::{History, WhenFull};
use epw_ros2::ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use std::time::{Duration, Instant};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let num = |name: &str, d: f64| -> Result<f64> { arg(name).map_or(Ok(d), |v| v.parse().with_context(|| format!("{name} {v}"))) };
    let out = arg("--out").context("--out FILE")?;
    let domain = num("--domain", 0.0)? as u16;
    let (v, publish_s, listen_s) = (num("--v", 0.5)?, num("--publish-s", 8.0)?, num("--listen-s", 3.0)?);
    let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).map_err(|e| anyhow!("{e:?}"))?;
    let mut node =
        ctx.new_node(NodeName::new("/test", "peer").map_err(|e| anyhow!("{e:?}"))?, NodeOptions::new()).map_err(|e| anyhow!("{e:?}"))?;
    let qos = QosProfile::publisher_default().reliability_reliable(WhenFull::Fail).history(History::KeepLast { depth: 10 });
    let t_cmd = node
        .create_topic(&Name::new("/", "cmd_vel").map_err(|e| anyhow!("{e:?}"))?, MessageTypeName::new("geometry_msgs", "Twist"), &qos)
        .map_err(|e| anyhow!("{e:?}"))?;
    let t_odom = node
        .create_topic(&Name::new("/", "odom").map_err(|e| anyhow!("{e:?}"))?, MessageTypeName::new("nav_msgs", "Odometry"), &qos)
        .map_err(|e| anyhow!("{e:?}"))?;
    let publisher = node.create_publisher::<Twist>(&t_cmd, None).map_err(|e| anyhow!("{e:?}"))?;
    let odom = node.create_subscription::<Odometry>(&t_odom, Some(qos.clone())).map_err(|e| anyhow!("{e:?}"))?;
    let start = Instant::now();
    let mut publisher = Some(publisher);
    let (mut published, mut k) = (0u64, 0u64);
    let mut heard: Vec<(f64, f64, f64)> = Vec::new();
    let mut first_odom_at = None;
    loop {
        let t = start.elapsed().as_secs_f64();
        if t >= publish_s + listen_s {
            break;
        }
        if t >= publish_s {
            publisher = None;
        }
        if let Some(p) = &publisher
            && t >= k as f64 * 0.05
        {
            k += 1;
            if p.publish(Twist { linear: Vector3 { x: v, y: 0.0, z: 0.0 }, angular: Vector3::default() }).is_ok() {
                published += 1;
            }
        }
        while let Ok(Some((o, _))) = odom.take() {
            first_odom_at.get_or_insert(t);
            heard.push((o.header.stamp.as_s(), o.pose.pose.position.x, o.twist.twist.linear.x));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let rate = match (heard.first(), heard.last()) {
        (Some(a), Some(b)) if b.0 > a.0 => (heard.len() - 1) as f64 / (b.0 - a.0),
        _ => 0.0,
    };
    let last = heard.last().copied().unwrap_or_default();
    let top = heard.iter().map(|h| h.2).fold(0.0f64, f64::max);
    let report = format!(
        "{{\"published\":{published},\"odom\":{},\"odom_rate_hz\":{rate},\"first_odom_s\":{},\"last_x_m\":{},\"last_v_m_s\":{},\"top_v_m_s\":{top}}}",
        heard.len(),
        first_odom_at.unwrap_or(-1.0),
        last.1,
        last.2
    );
    std::fs::write(&out, report).with_context(|| format!("cannot write {out}"))?;
    Ok(())
}
