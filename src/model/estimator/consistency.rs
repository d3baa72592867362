//! The filter's health over a run: the mean normalised innovation squared (NIS) against its
//! χ² band, and the share of innovations inside their 95 % bounds.
//!
//! When the model and its noise are right, each update's `NIS = νᵀS⁻¹ν` is `χ²(m)` for its
//! `m` readings and the updates are independent, so the sum over `N` updates is `χ²(Σm)`:
//! the mean NIS lies in `[χ²₀.₀₂₅(Σm), χ²₀.₉₇₅(Σm)] / N` with 95 % probability (Bar-Shalom,
//! Li, Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001, §5.4.2).
//! The quantiles are Wilson and Hilferty's cube-root approximation (1931), within 1e-3
//! relative for 30 or more degrees of freedom.

use super::Innovation;

/// The standard normal's 97.5 % quantile.
const Z_975: f64 = 1.959_963_984_540_054;

/// The `p` quantile of `χ²(k)` by Wilson–Hilferty, with `z` the standard normal's `p` quantile.
pub fn chi_square_quantile(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3).max(0.0)
}

/// Running NIS statistics of a filter.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NisStats {
    /// Updates counted.
    pub updates: usize,
    /// `Σ m` over the updates: the degrees of freedom of the summed NIS.
    pub degrees_of_freedom: usize,
    /// `Σ NIS`.
    pub nis_sum: f64,
    /// Innovation components counted.
    pub components: usize,
    /// Components with `|νᵢ| ≤ 1.96 √Sᵢᵢ`.
    pub inside_95: usize,
}

impl NisStats {
    /// Counts one update.
    pub fn push(&mut self, innovation: &Innovation) {
        let m = innovation.len;
        self.updates += 1;
        self.degrees_of_freedom += m;
        self.nis_sum += innovation.nis;
        for i in 0..m {
            self.components += 1;
            if innovation.values[i].abs() <= Z_975 * innovation.covariance[i][i].sqrt() {
                self.inside_95 += 1;
            }
        }
    }

    /// The mean NIS (0 before any update).
    pub fn mean(&self) -> f64 {
        if self.updates == 0 {
            0.0
        } else {
            self.nis_sum / self.updates as f64
        }
    }

    /// The 95 % band of the mean NIS for a right model: `[lo, hi]` (zeros before any update).
    pub fn band_95(&self) -> [f64; 2] {
        if self.updates == 0 {
            return [0.0; 2];
        }
        let k = self.degrees_of_freedom as f64;
        let n = self.updates as f64;
        [
            chi_square_quantile(k, -Z_975) / n,
            chi_square_quantile(k, Z_975) / n,
        ]
    }

    /// The share of innovation components inside their 95 % bounds (0 before any update).
    pub fn share_inside_95(&self) -> f64 {
        if self.components == 0 {
            0.0
        } else {
            self.inside_95 as f64 / self.components as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_hilferty_matches_tabulated_quantiles() {
        // χ² quantiles from Abramowitz & Stegun, Table 26.8 (and scipy.stats.chi2.ppf):
        // χ²₀.₉₇₅(100) = 129.561, χ²₀.₀₂₅(100) = 74.222, χ²₀.₉₇₅(30) = 46.979.
        for (k, z, expected) in [
            (100.0, Z_975, 129.561),
            (100.0, -Z_975, 74.222),
            (30.0, Z_975, 46.979),
        ] {
            let q = chi_square_quantile(k, z);
            assert!((q / expected - 1.0).abs() < 1e-3, "χ²({k}) at z = {z}: {q}");
        }
    }
}
