//! The wheel-speed estimator: one per drive, fed each MotorFeedback's
//! encoder count on the drive's own sample clock, read by the scan cycle at
//! its own time ([`SpeedEstimator::speed_at`]). Pure: no clock, no I/O.

/// The wheel speed from a wrapping encoder count: a third-order tracking
/// loop on the position (poles at −bw, triple), which filters the count's
/// quantisation without differentiating it and follows a constant
/// acceleration without lag (a second-order loop lags by 2a/bw: 0.027 rad/s
/// at 2 rad/s² and 150 rad/s, five times the 0.2 % band).
///
/// The loop runs on the drive's clock, not on arrival times: the drive
/// samples its encoder every `sample_period_s`, so consecutive samples are
/// that far apart, or a whole number of periods when the alive counter says
/// frames were lost. When a frame reached the socket says nothing about when
/// it was sampled (arbitration, a late sender); timing samples by arrival
/// read that jitter as speed (0.3 ms of it gave 27 V voltage steps).
/// Arrival times serve only to notice what the counter cannot say (a sender
/// that stopped and resumed: see [`SpeedEstimator::sample`]) and to check
/// the drive's rate against the configured period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpeedEstimator {
    rad_per_count: f64,
    k1: f64,
    k2: f64,
    k3: f64,
    sample_period_s: f64,
    last: Option<LastSample>,
    position_rad: f64,
    est_position_rad: f64,
    est_speed_rad_s: f64,
    est_accel_rad_s2: f64,
    resyncs: u64,
    window_start_s: f64,
    window_steps: u32,
    rate_ratio: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct LastSample {
    counts: u32,
    counter: u8,
    arrival_s: f64,
}

/// Counter steps one sample may cover: what the alive check tolerates (two
/// lost frames, a step of 3); anything else is a broken chain.
const MAX_SAMPLE_STEPS: u8 = can_proto::e2e::DEFAULT_MAX_DELTA;
/// Samples per window of the rate check (1 s at 1 kHz).
pub const RATE_WINDOW_SAMPLES: u32 = 1000;
/// How long the speed is carried forward at the estimated acceleration
/// after the newest sample arrived, s (beyond it the supervisor's feedback
/// timeout acts).
const MAX_EXTRAPOLATION_S: f64 = 0.05;

impl SpeedEstimator {
    /// An estimator for `counts_per_rev` with bandwidth `bw_rad_s`, for a
    /// drive that samples every `sample_period_s`.
    pub fn new(counts_per_rev: u32, bw_rad_s: f64, sample_period_s: f64) -> SpeedEstimator {
        SpeedEstimator {
            sample_period_s,
            rad_per_count: core::f64::consts::TAU / counts_per_rev as f64,
            k1: 3.0 * bw_rad_s,
            k2: 3.0 * bw_rad_s * bw_rad_s,
            k3: bw_rad_s * bw_rad_s * bw_rad_s,
            ..SpeedEstimator::default()
        }
    }

    /// Forgets the stream (after a feedback loss).
    pub fn reset(&mut self) {
        self.last = None;
        self.est_speed_rad_s = 0.0;
        self.est_accel_rad_s2 = 0.0;
        self.window_steps = 0;
        self.rate_ratio = None;
    }

    /// One accepted drive sample: its encoder count, its alive counter and
    /// when it reached the socket (`arrival_s`, the caller's clock).
    ///
    /// The counter's step says how many drive periods passed since the last
    /// sample (1, or up to 3 with lost frames). Frames may come late or back
    /// to back; they may not come *later than their counter allows*: a gap
    /// in arrival longer than (step + ½) periods means the sender stopped
    /// without stepping its counter, or the counter chain broke, so the
    /// number of periods is unknown. Then the position is re-anchored on
    /// this sample and the speed and acceleration are kept (a resync),
    /// instead of reading an unknown time as speed.
    #[inline]
    pub fn sample(&mut self, counts: u32, counter: u8, arrival_s: f64) {
        let t = self.sample_period_s;
        let Some(prev) = self.last else {
            self.position_rad = 0.0;
            self.est_speed_rad_s = 0.0;
            self.est_accel_rad_s2 = 0.0;
            self.est_position_rad = 0.0;
            self.last = Some(LastSample { counts, counter, arrival_s });
            self.window_start_s = arrival_s;
            self.window_steps = 0;
            return;
        };
        self.last = Some(LastSample { counts, counter, arrival_s });
        self.position_rad += counts.wrapping_sub(prev.counts) as i32 as f64 * self.rad_per_count;
        let steps = can_proto::e2e::counter_step(prev.counter, counter);
        let gap_s = arrival_s - prev.arrival_s;
        self.window_steps += u32::from(steps.max(1));
        if steps == 0 || steps > MAX_SAMPLE_STEPS || gap_s > (f64::from(steps) + 0.5) * t {
            self.resyncs += 1;
            self.est_position_rad = self.position_rad + t * self.est_speed_rad_s;
        } else {
            // The estimate is for the sample after the last; lost frames
            // move it on to this one.
            if steps > 1 {
                self.predict(f64::from(steps - 1) * t);
            }
            // Semi-implicit update of the tracking loop over one period.
            let e = self.position_rad - self.est_position_rad;
            self.est_accel_rad_s2 += t * self.k3 * e;
            self.est_speed_rad_s += t * (self.est_accel_rad_s2 + self.k2 * e);
            self.est_position_rad += t * (self.est_speed_rad_s + self.k1 * e);
        }
        if self.window_steps >= RATE_WINDOW_SAMPLES {
            self.rate_ratio = Some((arrival_s - self.window_start_s) / (f64::from(self.window_steps) * t));
            self.window_start_s = arrival_s;
            self.window_steps = 0;
        }
        // Keep the numbers small over long runs.
        if self.position_rad.abs() > 1e6 {
            self.est_position_rad -= self.position_rad;
            self.position_rad = 0.0;
        }
    }

    fn predict(&mut self, dt_s: f64) {
        self.est_speed_rad_s += dt_s * self.est_accel_rad_s2;
        self.est_position_rad += dt_s * self.est_speed_rad_s;
    }

    /// The speed at `now_s` (the caller's clock), rad/s: the newest
    /// sample's estimate carried forward at the estimated acceleration;
    /// zero before the first sample.
    #[inline]
    pub fn speed_at(&self, now_s: f64) -> f64 {
        match self.last {
            Some(l) => self.est_speed_rad_s + self.est_accel_rad_s2 * (now_s - l.arrival_s).clamp(0.0, MAX_EXTRAPOLATION_S),
            None => 0.0,
        }
    }

    /// Samples whose timing the counter could not give (see
    /// [`SpeedEstimator::sample`]).
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }

    /// The drive's sample rate against the configured period over the last
    /// full window of [`RATE_WINDOW_SAMPLES`] periods: arrival time spanned
    /// over counted periods (1 when they agree; 2 when the drive samples at
    /// half the configured rate). `None` until a window is full.
    pub fn rate_ratio(&self) -> Option<f64> {
        self.rate_ratio
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_proto::defs;

    /// A wheel at `w_rad_s` sampled by a drive every millisecond, counts
    /// from near the 32-bit wrap: (counts, counter) of sample `k`.
    fn drive_sample(k: u64, w_rad_s: f64) -> (u32, u8) {
        let cpr = defs::COUNTS_PER_REV as f64;
        let theta0 = 4_294_000_000.0f64;
        let counts = theta0 + w_rad_s * k as f64 * 1e-3 / core::f64::consts::TAU * cpr;
        ((counts as u64 % (1u64 << 32)) as u32, (k % 15) as u8)
    }

    fn estimator() -> SpeedEstimator {
        SpeedEstimator::new(defs::COUNTS_PER_REV, 150.0, 1e-3)
    }

    #[test]
    fn speed_estimator_tracks_through_the_wrap_whatever_the_arrival_jitter() {
        // Arrivals up to 0.6 ms late (a fixed pseudo-random pattern): the
        // estimate is the same as with punctual arrivals, as the loop runs
        // on the drive's clock.
        let (mut punctual, mut late) = (estimator(), estimator());
        let mut worst = 0.0f64;
        for k in 0..3000u64 {
            let (c, n) = drive_sample(k, 3.0);
            let t = k as f64 * 1e-3;
            punctual.sample(c, n, t);
            late.sample(c, n, t + ((k * 7919) % 600) as f64 * 1e-6);
            if k > 200 {
                worst = worst.max((late.speed_at(t + 1e-3) - 3.0).abs());
                assert!((punctual.speed_at(t) - 3.0).abs() < 0.02, "sample {k}: {}", punctual.speed_at(t));
            }
        }
        assert!(worst < 0.02, "late arrivals moved the estimate by {worst} rad/s");
        assert_eq!((punctual.resyncs(), late.resyncs()), (0, 0));
        // The rate check sees the configured period.
        let r = late.rate_ratio().unwrap();
        assert!((r - 1.0).abs() < 0.01, "{r}");
    }

    #[test]
    fn lost_frames_bunched_frames_and_a_silent_sender_read_as_no_speed_change() {
        let mut e = estimator();
        let mut k = 0u64;
        let feed = |e: &mut SpeedEstimator, k: u64, arrival_s: f64| {
            let (c, n) = drive_sample(k, 2.0);
            e.sample(c, n, arrival_s);
        };
        while k < 500 {
            feed(&mut e, k, k as f64 * 1e-3);
            k += 1;
        }
        let steady = e.speed_at(k as f64 * 1e-3);
        assert!((steady - 2.0).abs() < 0.01, "{steady}");
        // Two frames lost on the bus: the counter steps by 3.
        k += 2;
        feed(&mut e, k, k as f64 * 1e-3);
        assert!((e.speed_at(k as f64 * 1e-3) - 2.0).abs() < 0.01, "after lost frames: {}", e.speed_at(k as f64 * 1e-3));
        // A sender 5 periods late, then 5 frames back to back.
        let t_late = (k + 6) as f64 * 1e-3;
        for _ in 0..5 {
            k += 1;
            feed(&mut e, k, t_late);
            assert!((e.speed_at(t_late) - 2.0).abs() < 0.01, "bunched frame {k}: {}", e.speed_at(t_late));
        }
        assert_eq!(e.resyncs(), 1, "only the late first frame of the bunch has no timing");
        k += 1;
        feed(&mut e, k, t_late + 1e-3);
        // A sender that stopped for 8 periods without stepping its counter:
        // the arrival gap says so, the position re-anchors, the speed holds.
        // (Timed by the counter alone, it would read 9 × 2 rad/s.)
        let before = e.resyncs();
        let mut silent = e;
        let (c, _) = drive_sample(k + 9, 2.0);
        let (_, n) = drive_sample(k + 1, 2.0);
        silent.sample(c, n, t_late + 10e-3);
        assert_eq!(silent.resyncs(), before + 1);
        assert!((silent.speed_at(t_late + 10e-3) - 2.0).abs() < 0.01, "{}", silent.speed_at(t_late + 10e-3));
        for j in 1..100u64 {
            let (c, _) = drive_sample(k + 9 + j, 2.0);
            let (_, n) = drive_sample(k + 1 + j, 2.0);
            silent.sample(c, n, t_late + (10 + j) as f64 * 1e-3);
            assert!((silent.speed_at(t_late + (10 + j) as f64 * 1e-3) - 2.0).abs() < 0.01, "after the silence, sample {j}");
        }
    }

    #[test]
    fn a_drive_at_another_rate_shows_in_the_rate_ratio_and_a_reset_forgets() {
        // The drive samples every 2 ms; epwd is configured for 1 ms.
        let mut e = estimator();
        assert_eq!(e.rate_ratio(), None);
        for k in 0..1001u64 {
            let (c, _) = drive_sample(2 * k, 1.0);
            e.sample(c, (k % 15) as u8, k as f64 * 2e-3);
        }
        let r = e.rate_ratio().unwrap();
        assert!((r - 2.0).abs() < 0.01, "{r}");
        e.reset();
        assert_eq!((e.rate_ratio(), e.speed_at(10.0)), (None, 0.0));
    }
}
