//! The drive's top speed from the seat's angles: for each actuator with
//! bands, the first band its angle is within gives its cap; above its top
//! band driving is locked. The least cap of the four is the drive's.

use super::SeatingConfig;

/// The top speed the seat allows, m/s (infinite: no cap), or `None` where
/// an actuator is above its top band (driving locked).
pub fn speed_cap_m_s(angle_deg: &[f64; 4], cfg: &SeatingConfig) -> Option<f64> {
    let mut cap = f64::INFINITY;
    for (a, c) in angle_deg.iter().zip(&cfg.actuators) {
        let bands = c.bands();
        if bands.is_empty() {
            continue;
        }
        // A NaN angle is above every band.
        let band = bands.iter().find(|b| *a <= b.up_to_deg)?;
        cap = cap.min(band.max_speed_m_s);
    }
    Some(cap)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_least_band_of_the_four_caps_the_drive_and_above_a_top_band_it_is_locked() {
        let c = SeatingConfig::default();
        assert_eq!(speed_cap_m_s(&[0.0; 4], &c), Some(f64::INFINITY));
        // Tilt 8° is still the first band; 8.1° the second.
        assert_eq!(speed_cap_m_s(&[8.0, 0.0, 0.0, 0.0], &c), Some(f64::INFINITY));
        assert_eq!(speed_cap_m_s(&[8.1, 0.0, 0.0, 0.0], &c), Some(0.6));
        assert_eq!(speed_cap_m_s(&[25.0, 40.0, 0.0, 0.0], &c), Some(0.25));
        assert_eq!(speed_cap_m_s(&[0.0, 0.0, 0.0, 10.0], &c), Some(0.4));
        assert_eq!(speed_cap_m_s(&[30.1, 0.0, 0.0, 0.0], &c), None, "tilt above its top band");
        assert_eq!(speed_cap_m_s(&[0.0, 0.0, 0.0, 15.5], &c), None, "lift above its top band");
        assert_eq!(speed_cap_m_s(&[f64::NAN, 0.0, 0.0, 0.0], &c), None);
        // An actuator without bands does not limit.
        let mut c = c;
        c.actuators[3].n_bands = 0;
        assert_eq!(speed_cap_m_s(&[0.0, 0.0, 0.0, 35.0], &c), Some(f64::INFINITY));
    }
}
