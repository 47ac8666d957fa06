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
