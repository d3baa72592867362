//! Whether the arm still behaves like the model: the NIS summed over a sliding window of
//! filter time, held to its χ² bound, and for how long it has been over it.
//!
//! For a right model the NIS of the updates in the window sum to `χ²(Σm)` (see
//! [`consistency`](super::consistency)); the bound is that distribution's 99.9 % quantile, so a
//! right model is over it in one window of 1000. Model errors the process noise does not cover
//! (a payload changed without telling the twin, a loosened joint, a sensor that slipped) keep
//! the innovations large update after update: the windowed sum stays over its bound. The
//! monitor reports
//!
//! - [`Agreement::Consistent`] while the sum is under its bound;
//! - [`Agreement::Suspect`] from the first update that puts it over;
//! - [`Agreement::Mismatch`] once it has stayed over for `mismatch_window_s` of filter time,
//!
//! and goes back to consistent as soon as the sum is under its bound again. A window of
//! 0.25 s at 200 encoder readings a second holds 100 degrees of freedom, where the bound is
//! 1.49 times the expected sum (χ²₀.₉₉₉(100) = 149.4): a single outlier cannot cross it, a mismatch worth reporting
//! does within a few windows.

use std::collections::VecDeque;

use super::consistency::chi_square_quantile;

/// The standard normal's 99.9 % quantile.
const Z_999: f64 = 3.090_232_306_167_813;

/// The most updates a window holds (older ones are dropped first): 8 s of the fastest rig's
/// three update streams at 1 kHz, far more than any sensible window needs.
const MAX_UPDATES: usize = 24_000;

/// Where the arm stands against the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Agreement {
    /// The windowed NIS is under its bound.
    Consistent,
    /// Over its bound since `since` (filter time, s), for less than the mismatch window.
    Suspect {
        /// When it went over.
        since: f64,
    },
    /// Over its bound since `since` for longer than the mismatch window.
    Mismatch {
        /// When it went over.
        since: f64,
    },
}

impl Agreement {
    /// `0` consistent, `1` suspect, `2` mismatch (the `consistency` field of the `estimate`
    /// message).
    pub fn code(self) -> u8 {
        match self {
            Agreement::Consistent => 0,
            Agreement::Suspect { .. } => 1,
            Agreement::Mismatch { .. } => 2,
        }
    }
}

/// The sliding-window NIS test (see the module docs).
#[derive(Debug, Clone)]
pub struct NisMonitor {
    window_s: f64,
    mismatch_s: f64,
    /// `(stamp, nis, readings)` of the updates in the window, in arrival order.
    updates: VecDeque<(f64, f64, usize)>,
    newest: f64,
    nis_sum: f64,
    dof: usize,
    agreement: Agreement,
    /// Times the agreement turned to mismatch.
    mismatches: u64,
}

impl NisMonitor {
    /// A monitor over `window_s` of filter time that reports a mismatch after `mismatch_s`
    /// over the bound (both in s, validated by the configuration).
    pub fn new(window_s: f64, mismatch_s: f64) -> Self {
        Self {
            window_s,
            mismatch_s,
            updates: VecDeque::with_capacity(MAX_UPDATES),
            newest: f64::NEG_INFINITY,
            nis_sum: 0.0,
            dof: 0,
            agreement: Agreement::Consistent,
            mismatches: 0,
        }
    }

    /// Forgets every update (the filter restarted); the mismatch count stays.
    pub fn clear(&mut self) {
        self.updates.clear();
        self.newest = f64::NEG_INFINITY;
        self.nis_sum = 0.0;
        self.dof = 0;
        self.agreement = Agreement::Consistent;
    }

    /// Counts one update of `readings` readings at `stamp` (s) with its `nis`, and returns
    /// the agreement after it. No allocation.
    pub fn push(&mut self, stamp: f64, nis: f64, readings: usize) -> Agreement {
        if self.updates.len() == MAX_UPDATES {
            self.updates.pop_front();
        }
        self.updates.push_back((stamp, nis, readings));
        self.newest = self.newest.max(stamp);
        let start = self.newest - self.window_s;
        self.updates.retain(|u| u.0 > start);
        // Summed afresh: a running sum would drift with the additions and removals.
        self.nis_sum = self.updates.iter().map(|u| u.1).sum();
        self.dof = self.updates.iter().map(|u| u.2).sum();
        let over = self.nis_sum > self.bound();
        self.agreement = match (over, self.agreement) {
            (false, _) => Agreement::Consistent,
            (true, Agreement::Consistent) => Agreement::Suspect { since: stamp },
            (true, Agreement::Suspect { since }) if self.newest - since >= self.mismatch_s => {
                self.mismatches += 1;
                Agreement::Mismatch { since }
            }
            (true, held) => held,
        };
        self.agreement
    }

    /// The agreement after the last update.
    pub fn agreement(&self) -> Agreement {
        self.agreement
    }

    /// `Σ NIS` over the window.
    pub fn window_nis(&self) -> f64 {
        self.nis_sum
    }

    /// Its degrees of freedom, `Σ m` over the window.
    pub fn window_degrees_of_freedom(&self) -> usize {
        self.dof
    }

    /// The 99.9 % quantile of `χ²(Σm)` the windowed sum is held to (∞ for an empty window).
    pub fn bound(&self) -> f64 {
        if self.dof == 0 {
            f64::INFINITY
        } else {
            chi_square_quantile(self.dof as f64, Z_999)
        }
    }

    /// Times the agreement turned to mismatch.
    pub fn mismatches(&self) -> u64 {
        self.mismatches
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{ChiSquared, Distribution};

    #[test]
    fn a_right_model_stays_consistent_and_a_wrong_one_turns_to_mismatch_after_the_window() {
        let mut m = NisMonitor::new(0.25, 0.5);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let chi2 = ChiSquared::new(2.0).unwrap();
        // 60 s of 200 Hz encoder pairs whose NIS is χ²(2): never a mismatch (one window
        // in 1000 is over its bound, never for 0.5 s on end).
        for k in 0..12_000 {
            let a = m.push(k as f64 * 0.005, chi2.sample(&mut rng), 2);
            assert!(!matches!(a, Agreement::Mismatch { .. }), "at step {k}");
        }
        assert_eq!(m.window_degrees_of_freedom(), 100);
        // χ²₀.₉₉₉(100) = 149.449 (Abramowitz & Stegun, Table 26.8).
        let bound = m.bound();
        assert!((bound / 149.449 - 1.0).abs() < 2e-3, "{bound}");
        // Innovations four times too large from 60 s on: suspect at once, mismatch 0.5 s
        // later, not before.
        let t0 = 60.0;
        let mut first_suspect = None;
        let mut first_mismatch = None;
        for k in 0..400 {
            let t = t0 + k as f64 * 0.005;
            match m.push(t, 16.0 * chi2.sample(&mut rng), 2) {
                Agreement::Suspect { .. } if first_suspect.is_none() => first_suspect = Some(t),
                Agreement::Mismatch { since } if first_mismatch.is_none() => {
                    first_mismatch = Some((t, since));
                }
                _ => {}
            }
        }
        let suspect = first_suspect.expect("suspect");
        let (mismatch, since) = first_mismatch.expect("mismatch");
        assert!(suspect - t0 < 0.1, "suspect after {} s", suspect - t0);
        assert_eq!(since, suspect);
        assert!(
            (mismatch - suspect - 0.5).abs() < 0.006,
            "{mismatch} {suspect}"
        );
        assert_eq!(m.mismatches(), 1);
        // Right again: consistent once the window holds only right updates.
        for k in 0..100 {
            m.push(t0 + 2.0 + k as f64 * 0.005, chi2.sample(&mut rng), 2);
        }
        assert_eq!(m.agreement(), Agreement::Consistent);
        m.clear();
        assert_eq!(m.window_degrees_of_freedom(), 0);
        assert_eq!(m.bound(), f64::INFINITY);
        assert_eq!(m.mismatches(), 1);
    }
}
