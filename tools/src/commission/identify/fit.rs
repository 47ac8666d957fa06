//! Least squares (ordinary and instrumental) and the estimates they give,
//! each with its 99 % interval.

use super::*;

/// One identified quantity.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Half the width of its 99 % interval.
    pub half_width: f64,
}

impl Estimate {
    pub(crate) fn new(value: f64, sigma: f64) -> Estimate {
        Estimate { value, half_width: Z * sigma }
    }

    /// Whether `x` is inside the interval.
    pub fn contains(&self, x: f64) -> bool {
        (x - self.value).abs() <= self.half_width
    }

    pub(crate) fn sigma(&self) -> f64 {
        self.half_width / Z
    }
}

/// A least-squares fit: its parameters, their covariance and residual.
#[derive(Debug, Clone)]
pub(crate) struct Fit {
    pub(crate) theta: DVector<f64>,
    pub(crate) cov: DMatrix<f64>,
    pub(crate) rms: f64,
    /// The fraction of the output's variance the fit explains.
    pub(crate) r2: f64,
    pub(crate) rows: usize,
}

/// Ordinary least squares over rows `(x, y)`.
pub(crate) fn least_squares(p: usize, rows: impl Iterator<Item = (Vec<f64>, f64)>) -> Option<Fit> {
    let mut xtx = DMatrix::<f64>::zeros(p, p);
    let mut xty = DVector::<f64>::zeros(p);
    let (mut n, mut sy, mut syy) = (0usize, 0.0, 0.0);
    let mut kept: Vec<(Vec<f64>, f64)> = Vec::new();
    for (x, y) in rows {
        for i in 0..p {
            xty[i] += x[i] * y;
            for j in 0..p {
                xtx[(i, j)] += x[i] * x[j];
            }
        }
        n += 1;
        sy += y;
        syy += y * y;
        kept.push((x, y));
    }
    if n <= p + 10 {
        return None;
    }
    // Scale the columns before inverting (their units differ by orders of magnitude).
    let scale = DVector::from_iterator(p, (0..p).map(|i| xtx[(i, i)].sqrt().max(1e-300)));
    let scaled = DMatrix::from_fn(p, p, |i, j| xtx[(i, j)] / (scale[i] * scale[j]));
    let inv = scaled.try_inverse()?;
    let inv = DMatrix::from_fn(p, p, |i, j| inv[(i, j)] / (scale[i] * scale[j]));
    let theta = &inv * &xty;
    let e: Vec<f64> = kept.iter().map(|(x, y)| y - (0..p).map(|i| x[i] * theta[i]).sum::<f64>()).collect();
    let rss: f64 = e.iter().map(|v| v * v).sum();
    let s2 = rss / (n - p) as f64;
    let var_y = syy / n as f64 - (sy / n as f64).powi(2);
    let cov = inv * s2;
    Some(Fit { cov, theta, rms: s2.sqrt(), r2: 1.0 - rss / n as f64 / var_y.max(1e-300), rows: n })
}

/// Instrumental variables over rows `(x, z, y)`: `θ = (ZᵀX)⁻¹ Zᵀy`, for
/// regressors measured with noise (the current, the encoder's speed) with
/// instruments uncorrelated with it (earlier voltages and speeds); its
/// covariance `s² (ZᵀX)⁻¹ ZᵀZ (XᵀZ)⁻¹`.
pub(crate) fn instrumental(p: usize, rows: impl Iterator<Item = (Vec<f64>, Vec<f64>, f64)>) -> Option<Fit> {
    let mut zx = DMatrix::<f64>::zeros(p, p);
    let mut zz = DMatrix::<f64>::zeros(p, p);
    let mut zy = DVector::<f64>::zeros(p);
    let mut kept = Vec::new();
    let (mut sy, mut syy) = (0.0, 0.0);
    for (x, z, y) in rows {
        for i in 0..p {
            zy[i] += z[i] * y;
            for j in 0..p {
                zx[(i, j)] += z[i] * x[j];
                zz[(i, j)] += z[i] * z[j];
            }
        }
        sy += y;
        syy += y * y;
        kept.push((x, y));
    }
    let n = kept.len();
    if n <= p + 10 {
        return None;
    }
    let scale = DVector::from_iterator(p, (0..p).map(|i| zz[(i, i)].sqrt().max(1e-300)));
    let zx_s = DMatrix::from_fn(p, p, |i, j| zx[(i, j)] / scale[i]);
    let inv = zx_s.try_inverse()?;
    let inv = DMatrix::from_fn(p, p, |i, j| inv[(i, j)] / scale[j]);
    let theta = &inv * &zy;
    let rss: f64 = kept.iter().map(|(x, y)| (y - (0..p).map(|i| x[i] * theta[i]).sum::<f64>()).powi(2)).sum();
    let s2 = rss / (n - p) as f64;
    let cov = &inv * &zz * inv.transpose() * s2;
    let var_y = syy / n as f64 - (sy / n as f64).powi(2);
    Some(Fit { theta, cov, rms: s2.sqrt(), r2: 1.0 - rss / n as f64 / var_y.max(1e-300), rows: n })
}

/// A function of a fit's parameters with its standard deviation (delta
/// method, central differences).
pub(crate) fn derived(fit: &Fit, f: impl Fn(&DVector<f64>) -> f64) -> (f64, f64) {
    let v = f(&fit.theta);
    let p = fit.theta.len();
    let mut g = DVector::<f64>::zeros(p);
    for i in 0..p {
        let h = 1e-6 * fit.theta[i].abs().max(1e-9);
        let mut a = fit.theta.clone();
        let mut b = fit.theta.clone();
        a[i] += h;
        b[i] -= h;
        g[i] = (f(&a) - f(&b)) / (2.0 * h);
    }
    let var = (g.transpose() * &fit.cov * &g)[(0, 0)];
    (v, var.max(0.0).sqrt())
}
