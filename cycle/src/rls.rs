//! A two-parameter recursive least-squares fit with additive forgetting:
//! the one estimator under the battery's fit (`v = v_oc − r·i`) and the
//! armature's (`u = s_r·Ra·i + s_k·k·ω`).
//!
//! **Forgetting, one rate per parameter**, in the additive form: each
//! parameter is a random walk of its own rate, so between samples its
//! variance grows by `rate² · dt`, and never beyond its prior (no wind-up
//! while a parameter is not seen). Multiplicative forgetting (one factor λ)
//! grows a variance only in proportion to itself and splits a change seen
//! in one direction between the parameters (battery::rls says how that
//! went wrong).

/// The fit: `theta`, its covariance `p` and the caps on its variances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rls2 {
    /// The parameters.
    pub theta: [f64; 2],
    /// Their covariance.
    pub p: [[f64; 2]; 2],
    /// The prior variances, the caps.
    cap: [f64; 2],
}

impl Rls2 {
    /// A fit from its prior: the values and their standard deviations
    /// (uncorrelated).
    pub fn new(theta: [f64; 2], sigma: [f64; 2]) -> Rls2 {
        let cap = [sigma[0] * sigma[0], sigma[1] * sigma[1]];
        Rls2 { theta, p: [[cap[0], 0.0], [0.0, cap[1]]], cap }
    }

    /// The forgetting for `dt_s`: each variance grows by its rate² · dt,
    /// up to its prior. A bad rate or interval forgets nothing.
    pub fn forget(&mut self, dt_s: f64, rate_per_sqrt_s: [f64; 2]) {
        let dt = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        for (i, rate) in rate_per_sqrt_s.into_iter().enumerate() {
            let rate = if rate.is_finite() { rate.max(0.0) } else { 0.0 };
            self.p[i][i] = (self.p[i][i] + rate * rate * dt).min(self.cap[i].max(self.p[i][i]));
        }
    }

    /// The prediction at the regressor `phi`.
    pub fn predict(&self, phi: [f64; 2]) -> f64 {
        phi[0] * self.theta[0] + phi[1] * self.theta[1]
    }

    /// The prediction's variance at `phi` (`φᵀ P φ`).
    pub fn variance_at(&self, phi: [f64; 2]) -> f64 {
        let pphi = self.p_phi(phi);
        (phi[0] * pphi[0] + phi[1] * pphi[1]).max(0.0)
    }

    fn p_phi(&self, phi: [f64; 2]) -> [f64; 2] {
        [self.p[0][0] * phi[0] + self.p[0][1] * phi[1], self.p[1][0] * phi[0] + self.p[1][1] * phi[1]]
    }

    /// One sample `y` at `phi` with the measurement's standard deviation
    /// `sigma_e`; returns the innovation (`y` less the prediction before).
    pub fn update(&mut self, phi: [f64; 2], y: f64, sigma_e: f64) -> f64 {
        let pphi = self.p_phi(phi);
        let s = phi[0] * pphi[0] + phi[1] * pphi[1] + sigma_e * sigma_e;
        let e = y - self.predict(phi);
        for i in 0..2 {
            self.theta[i] += pphi[i] / s * e;
            for j in 0..2 {
                self.p[i][j] -= pphi[i] * pphi[j] / s;
            }
        }
        e
    }
}
