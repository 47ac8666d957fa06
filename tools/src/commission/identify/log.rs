//! A commissioning log read back: candump lines decoded into one sample
//! per feedback period (unwrapped angles, currents, the command in effect).

use super::*;

/// One feedback period of a log: both drives' samples and what was
/// commanded over the period that ended with them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// When the drives sampled it (the period it ended), on the log's clock, s.
    pub t_s: f64,
    /// Unwrapped wheel angles `[R, L]`, rad.
    pub theta_rad: [f64; 2],
    /// Measured currents `[R, L]`, A.
    pub current_a: [f64; 2],
    /// The command in effect over the period `[R, L]`, V (the last
    /// VoltageCommand logged before the sample time).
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
    /// The encoder's count, rad of wheel.
    pub quantum_rad: f64,
}

/// Reads a candump log of a commissioning run.
///
/// Each drive's frames are placed in the period they were sampled in, not
/// the one they arrived in: a frame may arrive up to a period late (the
/// drives' jitter), after the command sent at the next tick. Per drive the
/// alive counter numbers the frames (a gap in it, resolved by the log time
/// past the counter's wrap, is lost frames); the least delayed frame of a
/// drive anchors its clock (sample time = anchor + number × period); the
/// two drives' frames of one period make a sample, and the sample takes the
/// last VoltageCommand logged before its sample time, the one that drove
/// the period that ended there.
pub fn read_log(path: &Path, stage: Stage, counts_per_rev: u32) -> Result<Record> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let rad_per_count = std::f64::consts::TAU / counts_per_rev as f64;
    // Pass 1: the frames, in log order, with their log times in µs.
    let mut cmds: Vec<(i64, VoltageCommand)> = Vec::new();
    let mut pitches: Vec<(i64, f64)> = Vec::new();
    let mut fbs: [Vec<(i64, MotorFeedback)>; 2] = [Vec::new(), Vec::new()];
    let mut rejected = 0u64;
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let l = can_proto::log::parse_line(line).map_err(|e| anyhow::anyhow!("{}:{}: {e:?}", path.display(), n + 1))?;
        let Some(frame) = l.frame.to_frame() else { continue };
        let t_us = (l.timestamp_s.unwrap_or(n as f64 * 1e-3) * 1e6).round() as i64;
        if defs::by_id(frame.id).is_none() {
            continue;
        }
        match Message::decode(&frame) {
            Ok(Message::VoltageCommand(v)) => cmds.push((t_us, v)),
            Ok(Message::Inclinometer(i)) => pitches.push((t_us, i.pitch_rad)),
            Ok(Message::MotorFeedback(fb)) => fbs[fb.side.index()].push((t_us, fb)),
            Ok(_) => {}
            Err(_) => rejected += 1,
        }
    }
    // The period: the median interval between the right drive's frames.
    let mut intervals: Vec<i64> = fbs[0].windows(2).map(|w| w[1].0 - w[0].0).collect();
    if fbs[0].len().min(fbs[1].len()) < 1000 {
        bail!("{}: {} feedback periods; a commissioning log has thousands (is it one?)", path.display(), fbs[0].len().min(fbs[1].len()));
    }
    intervals.sort_unstable();
    let period_us = intervals[intervals.len() / 2];
    if period_us <= 0 {
        bail!("{}: the feedback frames have no usable timestamps", path.display());
    }
    // Pass 2: per drive, each frame's number, then its sample time.
    let mut numbered: [Vec<(i64, MotorFeedback, bool)>; 2] = [Vec::new(), Vec::new()];
    let mut anchors = [0i64; 2];
    for w in 0..2 {
        let mut prev: Option<(i64, i64, u8)> = None; // (number, log time, counter)
        let mut anchor_us = i64::MAX;
        let mut rows = Vec::with_capacity(fbs[w].len());
        for &(t_us, fb) in &fbs[w] {
            let (num, cont) = match prev {
                None => (0, false),
                Some((n0, t0, c0)) => {
                    let d = can_proto::e2e::counter_step(c0, fb.counter);
                    if d == u8::MAX {
                        rejected += 1;
                        continue;
                    }
                    // Steps ≡ d (mod 15): the one nearest what the log time says.
                    let m = i64::from(can_proto::e2e::COUNTER_VALUES);
                    let elapsed = ((t_us - t0) as f64 / period_us as f64).round() as i64;
                    let mut step = i64::from(d);
                    while step + m / 2 < elapsed {
                        step += m;
                    }
                    if step == 0 {
                        // The same counter again: a repeated frame.
                        rejected += 1;
                        continue;
                    }
                    (n0 + step, step == 1)
                }
            };
            prev = Some((num, t_us, fb.counter));
            anchor_us = anchor_us.min(t_us - num * period_us);
            rows.push((num, fb, cont));
        }
        anchors[w] = anchor_us;
        numbered[w] = rows;
    }
    // The drives sample in the same periods: a drive none of whose frames
    // came on time has its anchor a whole period (or more) late, which the
    // other drive's shows. Each anchor keeps its place within the period
    // and takes the earliest drive's period.
    let first = anchors[0].min(anchors[1]);
    let anchors = anchors.map(|a| a - period_us * ((a - first) as f64 / period_us as f64).round() as i64);
    let numbered: [Vec<(i64, MotorFeedback, bool)>; 2] =
        [0, 1].map(|w| numbered[w].iter().map(|&(num, fb, cont)| (anchors[w] + num * period_us, fb, cont)).collect());
    // Pass 3: the two drives' frames of one period make a sample.
    let mut samples = Vec::new();
    let mut theta = [0.0f64; 2];
    let mut last_counts: [Option<u32>; 2] = [None, None];
    let (mut ci, mut pi) = (0usize, 0usize);
    let (mut cmd, mut pitch): (Option<VoltageCommand>, f64) = (None, 0.0);
    let (mut i, mut j) = (0usize, 0usize);
    let (r, l) = (&numbered[0], &numbered[1]);
    let mut prev_t: Option<i64> = None;
    let mut cont_run = [true; 2];
    while i < r.len() && j < l.len() {
        let (tr, tl) = (r[i].0, l[j].0);
        // The drives' clocks may differ by less than half a period.
        if tl < tr - period_us / 2 {
            cont_run[1] = false;
            j += 1;
            continue;
        }
        if tr < tl - period_us / 2 {
            cont_run[0] = false;
            i += 1;
            continue;
        }
        let t = tr.min(tl);
        for (w, c) in [r[i].1.position_counts, l[j].1.position_counts].into_iter().enumerate() {
            match last_counts[w] {
                Some(c0) => theta[w] += c.wrapping_sub(c0) as i32 as f64 * rad_per_count,
                None => theta[w] = c as f64 * rad_per_count,
            }
            last_counts[w] = Some(c);
        }
        while ci < cmds.len() && cmds[ci].0 < t {
            cmd = Some(cmds[ci].1);
            ci += 1;
        }
        while pi < pitches.len() && pitches[pi].0 < t {
            pitch = pitches[pi].1;
            pi += 1;
        }
        let (enabled, release_brake, voltage_v) = cmd.map_or((false, false, [0.0; 2]), |c| (c.enable, c.release_brake, c.voltage_v));
        let continuous = r[i].2 && l[j].2 && cont_run[0] && cont_run[1] && prev_t.is_some_and(|p| t - p == period_us);
        samples.push(Sample {
            t_s: t as f64 * 1e-6,
            theta_rad: theta,
            current_a: [r[i].1.current_a, l[j].1.current_a],
            voltage_v: if enabled { voltage_v } else { [0.0; 2] },
            enabled,
            release_brake,
            pitch_rad: pitch,
            continuous,
        });
        prev_t = Some(t);
        cont_run = [true; 2];
        i += 1;
        j += 1;
    }
    if samples.len() < 1000 {
        bail!("{}: {} feedback periods; a commissioning log has thousands (is it one?)", path.display(), samples.len());
    }
    Ok(Record { stage, path: path.to_path_buf(), samples, period_s: period_us as f64 * 1e-6, rejected, quantum_rad: rad_per_count })
}

impl Record {
    /// The record with each sample given the command logged `d` periods
    /// before its own: the command that was in effect at the bridge, where
    /// the electrical fit found it `d` periods late. The frames of a drive
    /// whose every frame is late by up to a period (its jitter) look, on
    /// the log's clock, like frames of the next period, so the late command
    /// is the delay the fit finds; the mechanical fits then take it from
    /// here. The first `d` samples have no command: the bridge is off.
    pub fn with_command_delay(&self, d: usize) -> Record {
        let mut r = self.clone();
        for n in 0..r.samples.len() {
            let from = n.checked_sub(d).map(|m| self.samples[m]);
            let s = &mut r.samples[n];
            match from {
                Some(c) => {
                    s.voltage_v = c.voltage_v;
                    s.enabled = c.enabled;
                    s.release_brake = c.release_brake;
                }
                None => {
                    s.voltage_v = [0.0; 2];
                    s.enabled = false;
                }
            }
        }
        r
    }
}
