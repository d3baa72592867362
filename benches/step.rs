//! One physics step of the twin (`Twin::step`, 1 ms, Gauss–Legendre 4 with its stage solve)
//! at 2, 4 and 8 retained modes, in the free-vibration state after a 3 N·m × 2 s spin-up
//! (hub at ≈ 8.6 rad/s, tip swinging ≈ 0.1 m): the state the node spends its time in.
//!
//! Results, 2026-12-13, 2-core shared machine under load average ≈ 10–12 from parallel
//! builds (criterion medians; absolute numbers swing with load, compare side by side):
//!
//! | modes | sub-steps | time per 1 ms step | steps/s |
//! |---|---|---|---|
//! | 2 | 1 | 4.9–7.6 µs | ≈ 1.5e5 |
//! | 4 | 1 | 12.3 µs | ≈ 8e4 |
//! | 8 | 3 | 147 µs | ≈ 7e3 |
//!
//! After the stopping rule on the estimated remaining error, load average ≈ 7: 3.6 µs,
//! 7.6 µs and 92.5 µs (≈ 2.8e5, 1.3e5 and 1.1e4 steps/s); a separate run, not side by side
//! with the rows above, so the instruction counts below are the comparison to trust.
//!
//! Instructions per `Twin::step` (callgrind, repeatable; mean over the 2.5 s spin-up and 2 s
//! of free vibration), and the simplified-Newton iterations and Jacobian refreshes in the free
//! vibration, before and after the stopping rule on the estimated remaining error:
//!
//! | modes | instructions before → after | iterations per step | refreshes per 1000 steps |
//! |---|---|---|---|
//! | 2 | 43.3k → 38.9k (−10 %) | 6.72 → 6.22 | 34 → 20 |
//! | 4 | 108.0k → 93.8k (−13 %) | 6.94 → 6.27 | 69 → 44 |
//! | 8 | 1047k → 1038k (−1 %) | 17.96 → 17.96 | 26 → 23 |
//!
//! The 1e6 steps/s target at 4 modes is missed: each step is an implicit Gauss–Legendre
//! solve converged to round-off (≈ 6 simplified-Newton iterations, 2 model evaluations each,
//! plus an occasional Jacobian refresh); 80 % of the time is in the model evaluation (the
//! `n⁴` quartic-tensor contraction and the mass-matrix Cholesky). 8 modes also pay 3 sub-steps
//! (`hω ≤ 0.6` for the 216 Hz mode) and a 40 × 40 iteration matrix.

use criterion::{Criterion, criterion_group, criterion_main};
use sff_twin::model::{Command, Twin, TwinSettings};

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("twin_step");
    for modes in [2usize, 4, 8] {
        let settings = TwinSettings {
            modes,
            ..TwinSettings::default()
        };
        let mut twin = Twin::new(&settings).expect("default arm builds");
        for k in 0..2500 {
            let tau = if k < 2000 { 3.0 } else { 0.0 };
            twin.step(Command::Torque(tau)).expect("finite");
        }
        group.bench_function(format!("{modes}_modes"), |b| {
            b.iter(|| twin.step(Command::Torque(0.0)).expect("finite"))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
