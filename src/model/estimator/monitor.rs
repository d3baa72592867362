//! Whether the arm still behaves like the model: a sequential test of the innovations
//! (Page's CUSUM of their log-likelihood ratio), and the NIS summed over a sliding window of
//! filter time beside it as a figure to show.
//!
//! # What the innovations of a right model hold
//! For the filter's own model the innovations are white, `ν ~ N(0, S)`, and the NIS of an
//! update of `m` readings is `χ²(m)` (see [`consistency`](super::consistency)). A real arm is
//! never the reduced model: on the full-FEM exact-kinematics arm of the default parameters
//! (`tests/verdict_independent.rs`: 10 elements, 60 s of torque pulse pairs, two encoders of
//! 2e-4 rad at 200 Hz, the filter at 4 modes told that noise) the normalised innovations
//! `u = ν/√S` have no bias (|mean| ≤ 0.02), the motor's `E[u²]` is 0.86–0.92, the hub's
//! 2.02–2.06, with a lag-1 correlation of −0.1 and −0.3: the modes the model drops and its
//! other discretisation move the hub by what looks, sampled at 200 Hz, like a second white
//! noise as large as the encoder's, which the filter, trusting the hub too much, half follows
//! (hence the negative correlation). The NIS per reading is 1.46–1.50, during the pulses as
//! between them (1.64–1.85 on a 6-element truth). Held to the 99.9 % quantile of its `χ²`, a
//! window of 0.25 s (1.49 times its mean) is over it 43–45 % of the time on the right arm. A
//! payload 50 % heavier makes the NIS per reading 3.9–4.1 (the hub's `E[u²]` 7, lag-1 +0.6),
//! between the pulses as during them: the ringing at the wrong frequencies goes on; 50 %
//! lighter 10–11, a joint of half the stiffness several hundred. The wrong arms are 2.6 times
//! and more further off than the right one: a window held to a bound of the right model's own
//! statistics cannot see the gap, a test with a margin for the model's own error can.
//!
//! # The test
//! The change to detect is innovations whose variance is `λ` times what the filter expects
//! (`shadow.mismatch_variance_ratio`, default 8). Per update, the log-likelihood ratio of
//! `N(0, λS)` against `N(0, S)` is `ℓ = ½(1 − 1/λ) NIS − ½ m ln λ`, and Page's CUSUM
//! `g ← max(0, g + ℓ)` is the optimal sequential test between the two (the least delay for its
//! false-alarm rate, Lorden 1971). `g` rises on average only while the NIS per reading is
//! above `λ ln λ / (λ − 1)` (2.38 at `λ = 8`): the right arm's 1.5 makes it fall 0.8 nats
//! an update, the heavier payload's 4 makes it rise 1.4. An update brings at most
//! [`MAX_EVIDENCE_PER_READING`] a reading, so a glitch of a few updates (a 50 ms stall of
//! the loop that lost the commands: five updates of NIS 12–170, 41 nats in all) stays under
//! `h`. The monitor reports
//!
//! - [`Agreement::Mismatch`] once `g` reaches `shadow.mismatch_evidence` (`h`, nats, default
//!   60), and holds it while `g > 0`: it lets go only once the updates since have taken the
//!   evidence back, so a wrong arm that moves less between pulses stays a mismatch;
//! - [`Agreement::Suspect`] while `g ≥ h/2` short of a mismatch;
//! - [`Agreement::Consistent`] otherwise,
//!
//! with `since` the update at which `g` last left zero, Page's estimate of when the change
//! began. So that a mismatch does not outlast its evidence by hours after a long one, `g` is
//! held under `h` plus what a right model takes back in `shadow.mismatch_hold_s` (default 5 s;
//! `½(ln λ − 1 + 1/λ)` nats a reading, at the readings per second of the window): an arm that
//! behaves like the model again is consistent at most that long after. A lasting
//! mismatch is told, with the right arm, by telling the twin (a changed parameter rebuilds
//! the filter and clears the monitor).
//!
//! # Why this test
//! - **Process noise for the truncated modes** (or a larger encoder noise) would bring the
//!   right arm's NIS per reading towards 1: but the hub's extra variance is a white reading
//!   error, not a state the filter can carry, so it belongs in `R`, and a larger `R` on the
//!   hub is a margin of the same kind as `λ`, put in the filter, where it would make it follow
//!   the hub less on every arm and depend on how hard the arm is driven. The estimator's tuning stays the user's (`estimator.*`, `sensors.*`); the
//!   test carries the margin.
//! - **A test of a parameter's drift** (the payload or the joint stiffness in the state)
//!   names what changed but needs the motion to excite that parameter, a model of which
//!   parameters may change, and `2d + 1` states; a loosened joint and a heavier payload would
//!   each need their own.
//! - **A sequential test** accumulates the evidence while it lasts and spends it while the
//!   arm agrees: it neither trips on the right model's steady excess (its drift is negative
//!   below the margin) nor lets go between pulses of a wrong one (a window forgets in
//!   `nis_window_s`). Its false-alarm rate is that of a random walk of negative drift
//!   reaching `h`: on the right model's own innovations `P(g reaches h) ≤ e^{−h}` per
//!   excursion (Wald); with the right arm's excess the exponent is about `0.49 h` (the root
//!   of `E[e^{θℓ}] = 1` for a NIS 1.5 times too large, before the clip), and the measured
//!   figures are in the README ("Shadow a real arm").
//!
//! The windowed NIS (`shadow.nis_window_s`, against its 99.9 % quantile) is kept beside it as
//! the figure the `estimate` message shows: how large the innovations are now.

use std::collections::VecDeque;

use super::consistency::chi_square_quantile;

/// The standard normal's 99.9 % quantile.
const Z_999: f64 = 3.090_232_306_167_813;

/// The most evidence one update brings, nats a reading: `h = 60` then takes at least fifteen
/// updates of two readings (75 ms at 200 Hz), so neither an outlier nor a glitch of a few
/// updates makes a mismatch (module docs).
pub const MAX_EVIDENCE_PER_READING: f64 = 2.0;

/// The most updates a window holds (older ones are dropped first): 8 s of the fastest rig's
/// three update streams at 1 kHz, far more than any sensible window needs.
const MAX_UPDATES: usize = 24_000;

/// Where the arm stands against the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Agreement {
    /// The evidence against the model is under half the mismatch's.
    Consistent,
    /// At least half the evidence of a mismatch, gathered since `since` (filter time, s).
    Suspect {
        /// When the evidence began to gather.
        since: f64,
    },
    /// The evidence reached `shadow.mismatch_evidence` and has not been taken back.
    Mismatch {
        /// When the evidence began to gather.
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

/// How the monitor judges (validated by the configuration, `shadow.*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MismatchTest {
    /// Filter time the figure `Σ NIS` is summed over, s (`shadow.nis_window_s`).
    pub window_s: f64,
    /// `λ`, the innovations' variance over the filter's own that the test detects
    /// (`shadow.mismatch_variance_ratio`, > 1).
    pub variance_ratio: f64,
    /// `h`, the evidence of a mismatch, nats (`shadow.mismatch_evidence`, > 0).
    pub evidence: f64,
    /// How long a mismatch may outlast its evidence on an arm that agrees again, s
    /// (`shadow.mismatch_hold_s`, >= 0).
    pub hold_s: f64,
}

impl Default for MismatchTest {
    fn default() -> Self {
        Self {
            window_s: 0.25,
            variance_ratio: 8.0,
            evidence: 60.0,
            hold_s: 5.0,
        }
    }
}

/// The sequential test of the innovations with its window figure (see the module docs).
#[derive(Debug, Clone)]
pub struct NisMonitor {
    test: MismatchTest,
    /// `½(1 − 1/λ)`: the NIS's weight in the log-likelihood ratio.
    weight: f64,
    /// `½ ln λ`: a reading's cost in it.
    cost: f64,
    /// `(stamp, nis, readings)` of the updates in the window, in arrival order.
    updates: VecDeque<(f64, f64, usize)>,
    newest: f64,
    nis_sum: f64,
    dof: usize,
    /// The CUSUM `g`, nats.
    g: f64,
    /// The stamp of the update at which `g` last left zero.
    start: f64,
    agreement: Agreement,
    /// Times the agreement turned to mismatch.
    mismatches: u64,
}

impl NisMonitor {
    /// A monitor judging by `test` (its values validated by the configuration).
    pub fn new(test: MismatchTest) -> Self {
        let lambda = test.variance_ratio;
        Self {
            test,
            weight: 0.5 * (1.0 - 1.0 / lambda),
            cost: 0.5 * lambda.ln(),
            updates: VecDeque::with_capacity(MAX_UPDATES),
            newest: f64::NEG_INFINITY,
            nis_sum: 0.0,
            dof: 0,
            g: 0.0,
            start: f64::NAN,
            agreement: Agreement::Consistent,
            mismatches: 0,
        }
    }

    /// Forgets every update and the evidence (the filter restarted, or its model changed);
    /// the mismatch count stays.
    pub fn clear(&mut self) {
        self.updates.clear();
        self.newest = f64::NEG_INFINITY;
        self.nis_sum = 0.0;
        self.dof = 0;
        self.g = 0.0;
        self.start = f64::NAN;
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
        let start = self.newest - self.test.window_s;
        self.updates.retain(|u| u.0 > start);
        // Summed afresh: a running sum would drift with the additions and removals.
        self.nis_sum = self.updates.iter().map(|u| u.1).sum();
        self.dof = self.updates.iter().map(|u| u.2).sum();
        if self.g <= 0.0 {
            self.start = stamp;
        }
        let m = readings as f64;
        let llr = (self.weight * nis - self.cost * m).min(MAX_EVIDENCE_PER_READING * m);
        self.g = (self.g + llr).clamp(0.0, self.evidence_cap());
        let h = self.test.evidence;
        let held = matches!(self.agreement, Agreement::Mismatch { .. }) && self.g > 0.0;
        self.agreement = if self.g >= h || held {
            if !matches!(self.agreement, Agreement::Mismatch { .. }) {
                self.mismatches += 1;
            }
            Agreement::Mismatch { since: self.start }
        } else if self.g >= 0.5 * h {
            Agreement::Suspect { since: self.start }
        } else {
            Agreement::Consistent
        };
        self.agreement
    }

    /// The most evidence kept: `h` plus what a right model takes back in `hold_s` at the
    /// readings per second of the window (`½(ln λ − 1 + 1/λ)` nats a reading on average).
    fn evidence_cap(&self) -> f64 {
        let per_reading = self.cost - self.weight;
        let readings_per_s = self.dof as f64 / self.test.window_s;
        self.test.evidence + self.test.hold_s * per_reading * readings_per_s
    }

    /// The agreement after the last update.
    pub fn agreement(&self) -> Agreement {
        self.agreement
    }

    /// The evidence against the model, `g`, nats.
    pub fn evidence(&self) -> f64 {
        self.g
    }

    /// What it is judged by.
    pub fn test(&self) -> &MismatchTest {
        &self.test
    }

    /// `Σ NIS` over the window.
    pub fn window_nis(&self) -> f64 {
        self.nis_sum
    }

    /// Its degrees of freedom, `Σ m` over the window.
    pub fn window_degrees_of_freedom(&self) -> usize {
        self.dof
    }

    /// The 99.9 % quantile of `χ²(Σm)` the windowed sum is shown against (∞ for an empty
    /// window).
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

    /// 200 Hz encoder pairs from `from` s for `seconds`, the NIS `χ²(2)` scaled by
    /// `scale(t)`; the agreements.
    fn feed(
        m: &mut NisMonitor,
        rng: &mut rand_chacha::ChaCha8Rng,
        from: f64,
        seconds: f64,
        scale: impl Fn(f64) -> f64,
    ) -> Vec<(f64, Agreement)> {
        let chi2 = ChiSquared::new(2.0).unwrap();
        (0..(seconds * 200.0).round() as usize)
            .map(|k| {
                let t = from + k as f64 * 0.005;
                (t, m.push(t, scale(t) * chi2.sample(rng), 2))
            })
            .collect()
    }

    #[test]
    fn a_right_model_and_its_own_excess_never_trip_a_wrong_one_does_at_once_and_holds() {
        let mut m = NisMonitor::new(MismatchTest::default());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        // 60 s of a right model, then 60 s of innovations 1.5 times too large in variance (the
        // full-FEM arm's own excess, module docs): the CUSUM drifts down, never a mismatch.
        let right = feed(&mut m, &mut rng, 0.0, 60.0, |_| 1.0);
        assert!(right.iter().all(|(_, a)| *a == Agreement::Consistent));
        let excess = feed(&mut m, &mut rng, 60.0, 60.0, |_| 1.5);
        assert!(
            excess
                .iter()
                .all(|(_, a)| !matches!(a, Agreement::Mismatch { .. }))
        );
        assert_eq!(m.window_degrees_of_freedom(), 100);
        // χ²₀.₉₉₉(100) = 149.449 (Abramowitz & Stegun, Table 26.8).
        assert!((m.bound() / 149.449 - 1.0).abs() < 2e-3, "{}", m.bound());
        // Innovations four times too large from 120 s on: ℓ = ½·⅞·NIS − ln 8 clipped to 4
        // nats, 2.9 on average (NIS exponential of mean 32): h = 60 in about twenty updates;
        // `since` is where the evidence began.
        let t0 = 120.0;
        let wrong = feed(&mut m, &mut rng, t0, 2.0, |_| 16.0);
        let (first, since) = wrong
            .iter()
            .find_map(|(t, a)| match a {
                Agreement::Mismatch { since } => Some((*t, *since)),
                _ => None,
            })
            .expect("a mismatch");
        assert!(
            first - t0 < 0.25,
            "mismatch {} s after the change",
            first - t0
        );
        assert!((t0 - 0.05..=first).contains(&since), "since {since}");
        assert!(
            wrong
                .iter()
                .filter(|(t, _)| *t >= first)
                .all(|(_, a)| matches!(a, Agreement::Mismatch { .. }))
        );
        assert_eq!(m.mismatches(), 1);
        // Right again: held while the evidence, capped at h plus 5 s of what a right model
        // takes back (0.602 nats a reading at 400 readings a second: 1264 nats), is spent:
        // 5.25 s.
        let back = feed(&mut m, &mut rng, t0 + 2.0, 8.0, |_| 1.0);
        let released = back
            .iter()
            .find(|(_, a)| !matches!(a, Agreement::Mismatch { .. }))
            .map(|(t, _)| t - (t0 + 2.0))
            .expect("released");
        assert!(
            (4.6..5.6).contains(&released),
            "released after {released} s"
        );
        assert_eq!(m.agreement(), Agreement::Consistent);
        assert_eq!(m.mismatches(), 1);
        m.clear();
        assert_eq!(m.window_degrees_of_freedom(), 0);
        assert_eq!(m.bound(), f64::INFINITY);
        assert_eq!(m.evidence(), 0.0);
        assert_eq!(m.mismatches(), 1);
    }

    #[test]
    fn a_model_wrong_only_while_the_arm_moves_hard_is_held_between_the_pulses() {
        // Innovations 16 times too large in variance for 0.5 s every 2.5 s and twice between
        // (under the margin: the evidence falls 66 nats a second there; the arms 50 % off
        // give 4–11 times between their pulses): a window forgets in 0.25 s, the test holds
        // the mismatch from the first pulse to the end.
        let mut m = NisMonitor::new(MismatchTest::default());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let pulsed = |t: f64| {
            if (t - 1.0).rem_euclid(2.5) < 0.5 {
                16.0
            } else {
                2.0
            }
        };
        let run = feed(&mut m, &mut rng, 0.0, 30.0, pulsed);
        let first = run
            .iter()
            .position(|(_, a)| matches!(a, Agreement::Mismatch { .. }))
            .expect("a mismatch");
        assert!(run[first].0 < 1.25, "first at {}", run[first].0);
        assert!(
            run[first..]
                .iter()
                .all(|(_, a)| matches!(a, Agreement::Mismatch { .. }))
        );
        assert_eq!(m.mismatches(), 1);
    }
}
