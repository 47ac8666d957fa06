//! A commissioning log read back: candump lines decoded into one sample
//! per feedback period (unwrapped angles, currents, the command in effect).

use super::*;

/// One feedback period of a log: both drives' samples and what was
/// commanded over the period that ended with them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// The right drive's frame's log time, s.
    pub t_s: f64,
    /// Unwrapped wheel angles `[R, L]`, rad.
    pub theta_rad: [f64; 2],
    /// Measured currents `[R, L]`, A.
    pub current_a: [f64; 2],
    /// The command in effect over the period `[R, L]`, V (the last
    /// VoltageCommand before the frames).
    pub voltage_v: [f64; 2],
    /// That command had Enable.
    pub enabled: bool,
    /// That command released the brakes.
    pub release_brake: bool,
    /// The last inclinometer pitch, rad.
    pub pitch_rad: f64,
    /// This sample follows the previous one with no frame lost.
    pub continuous: bool,
}

/// A commissioning log, decoded.
#[derive(Debug, Clone)]
pub struct Record {
    /// Which stage it is.
    pub stage: Stage,
    /// Where it came from.
    pub path: PathBuf,
    /// One per feedback period.
    pub samples: Vec<Sample>,
    /// The feedback period, s (the median interval of the right drive's frames).
    pub period_s: f64,
    /// Frames refused (CRC, length, range).
    pub rejected: u64,
}

/// Reads a candump log of a commissioning run.
pub fn read_log(path: &Path, stage: Stage, counts_per_rev: u32) -> Result<Record> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let rad_per_count = std::f64::consts::TAU / counts_per_rev as f64;
    let mut samples = Vec::new();
    let mut cmd: Option<VoltageCommand> = None;
    let mut pitch = 0.0;
    let mut pending_r: Option<(f64, MotorFeedback, bool)> = None;
    let mut last: [Option<(u32, u8)>; 2] = [None, None];
    let mut theta = [0.0f64; 2];
    let mut rejected = 0u64;
    let mut intervals = Vec::new();
    let mut last_t_r: Option<f64> = None;
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let l = can_proto::log::parse_line(line).map_err(|e| anyhow::anyhow!("{}:{}: {e:?}", path.display(), n + 1))?;
        let Some(frame) = l.frame.to_frame() else { continue };
        let t = l.timestamp_s.unwrap_or(n as f64);
        if defs::by_id(frame.id).is_none() {
            continue;
        }
        match Message::decode(&frame) {
            Ok(Message::VoltageCommand(v)) => cmd = Some(v),
            Ok(Message::Inclinometer(i)) => pitch = i.pitch_rad,
            Ok(Message::MotorFeedback(fb)) => {
                let w = fb.side.index();
                let cont;
                if let Some((c, k)) = last[w] {
                    let delta = fb.position_counts.wrapping_sub(c) as i32;
                    theta[w] += delta as f64 * rad_per_count;
                    cont = can_proto::e2e::counter_step(k, fb.counter) == 1;
                } else {
                    theta[w] = fb.position_counts as f64 * rad_per_count;
                    cont = false;
                }
                last[w] = Some((fb.position_counts, fb.counter));
                if w == 0 {
                    if let Some(t0) = last_t_r {
                        intervals.push(t - t0);
                    }
                    last_t_r = Some(t);
                    // An R frame whose L never came is dropped with its pair.
                    pending_r = Some((t, fb, cont));
                } else if let Some((tr, r, cont_r)) = pending_r.take() {
                    let (enabled, release_brake, voltage_v) =
                        cmd.map_or((false, false, [0.0; 2]), |c| (c.enable, c.release_brake, c.voltage_v));
                    samples.push(Sample {
                        t_s: tr,
                        theta_rad: theta,
                        current_a: [r.current_a, fb.current_a],
                        voltage_v: if enabled { voltage_v } else { [0.0; 2] },
                        enabled,
                        release_brake,
                        pitch_rad: pitch,
                        continuous: cont && cont_r && !samples.is_empty(),
                    });
                } else {
                    // L without its R: the next sample starts a new run.
                    last[0] = None;
                }
            }
            Ok(_) => {}
            Err(_) => rejected += 1,
        }
    }
    if samples.len() < 1000 {
        bail!("{}: {} feedback periods; a commissioning log has thousands (is it one?)", path.display(), samples.len());
    }
    intervals.sort_by(f64::total_cmp);
    let period_s = (intervals[intervals.len() / 2] * 1e6).round() * 1e-6;
    if period_s.is_nan() || period_s <= 0.0 {
        bail!("{}: the feedback frames have no usable timestamps", path.display());
    }
    Ok(Record { stage, path: path.to_path_buf(), samples, period_s, rejected })
}
