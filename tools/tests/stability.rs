//! Issue 13, item 1: every loop's discrete-time stability is checked when a
//! configuration or scenario is loaded, and every configuration the checks
//! accept is stable: a property test runs the real loop (the scan cycle
//! against the emulator) over accepted tunings and control periods.

use epw_control::ControllerKind;
use epw_tools::sim::{self, DaemonSetup, Scenario};
use proptest::prelude::*;

fn scenario(rate_hz: f64, c1: f64, l: f64, filter_ms: f64) -> Option<Scenario> {
    Scenario::parse(&format!(
        "duration_s = 3.0\ncontrol_rate_hz = {rate_hz}\n[params]\nc1_per_s = {c1}\n\
         [clf]\nobserver_bandwidth_rad_s = {l}\ncurrent_derivative_filter_ms = {filter_ms}\n\
         [[joystick]]\nt_s = 0.2\nposition = \"N\"\n\
         [[disturbance]]\nmotor = \"R\"\ntorque_nm = 2.0\nstart_s = 1.2\nduration_s = 1.8\n"
    ))
    .ok()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// Any tuning the checks accept, at any accepted control period, drives
    /// the real loop without a fault, bounded and still: over the last half
    /// second, under a constant disturbance, the error swings by less than
    /// 0.01 rad/s about its trend and does not grow, and the voltage swings
    /// by less than 1.5 V (standard deviations),
    /// off the battery's limit. (An unstable loop swings between the
    /// battery's limits: 12 V and more. The voltage's ripple grows with the
    /// period: 0.04 V with the observer at 1 ms, up to 0.66 V at 2 ms with
    /// the raw di/dt; docs/model.md.)
    #[test]
    fn every_accepted_tuning_is_stable(
        period_ms in prop::sample::select(vec![0.5f64, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 10.0]),
        c1_frac in 0.02f64..1.0,
        l_frac in 0.02f64..1.0,
        filter_ms in 0.0f64..20.0,
        observer in any::<bool>(),
    ) {
        let t: f64 = period_ms * 1e-3;
        // Up to each limit the checks apply (the period's and the
        // estimator's), so a share of the draws lands near the edge.
        let lim = epw_control::stability::MAX_FRACTION_OF_LIMIT;
        let bw = epw_control::stability::DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S;
        let te = t.max(epw_control::stability::FEEDBACK_PERIOD_S);
        let (c1, l) = (c1_frac * (lim / te).min(lim * bw), l_frac * (lim / te).min(lim * bw));
        let Some(s) = scenario(1.0 / t, c1, l, filter_ms) else {
            // Refused for another reason (the feed-forward's margin): not an accepted case.
            return Ok(());
        };
        let kind = if observer { ControllerKind::ClfObserver } else { ControllerKind::Clf };
        let r = sim::run_with(&s, DaemonSetup::for_scenario(&s, kind), epw_plant::PlantConfig::default(), false, |_, _| {}).unwrap();
        prop_assert!(r.status.iter().all(|x| x.fault == can_proto::FaultCode::None), "a fault");
        let tail: Vec<_> = r.rows.iter().filter(|x| x.t_s >= 2.5).collect();
        prop_assert!(tail.iter().all(|x| x.voltage_v.iter().all(|v| v.is_finite() && v.abs() < s.params.battery_v - 0.5)));
        // Stable: no swing about its trend, and the trend settling, not
        // growing. A weak tuning may leave a steady error under the
        // disturbance, or still be settling towards it (with C1 = 1/s the
        // error moves with a 1 s time constant: 0.016 rad/s of standard
        // deviation about its mean over the last half second, rising or
        // falling, which is no swing); an unstable loop oscillates or
        // grows. So the swing is measured about the straight-line trend,
        // and the trend's rate over the second half of the tail may not
        // exceed its rate over the first (an exponential approach slows; a
        // divergence speeds up).
        let fit = |rows: &[&epw_model::trace::Row], w: usize| {
            let n = rows.len() as f64;
            let tm = rows.iter().map(|x| x.t_s).sum::<f64>() / n;
            let mean = rows.iter().map(|x| x.error_rad_s()[w]).sum::<f64>() / n;
            let slope = rows.iter().map(|x| (x.t_s - tm) * (x.error_rad_s()[w] - mean)).sum::<f64>()
                / rows.iter().map(|x| (x.t_s - tm).powi(2)).sum::<f64>();
            let sd = (rows.iter().map(|x| (x.error_rad_s()[w] - mean - slope * (x.t_s - tm)).powi(2)).sum::<f64>() / n).sqrt();
            (slope, sd)
        };
        let n = tail.len() as f64;
        let (early, late) = tail.split_at(tail.len() / 2);
        for w in 0..2 {
            let (_, sd) = fit(&tail, w);
            let (s1, s2) = (fit(early, w).0, fit(late, w).0);
            let vmean = tail.iter().map(|x| x.voltage_v[w]).sum::<f64>() / n;
            let vsd = (tail.iter().map(|x| (x.voltage_v[w] - vmean).powi(2)).sum::<f64>() / n).sqrt();
            prop_assert!(
                sd < 0.01 && vsd < 1.5 && s2.abs() <= s1.abs() + 0.01,
                "wheel {w}: error swing {sd:.4} rad/s about its trend, trend {s1:.4} then {s2:.4} rad/s², voltage sd {vsd:.3} V at {period_ms} ms, C1 {c1:.1}, L {l:.1}, filter {filter_ms:.1} ms"
            );
        }
    }
}
