//! One physics step of the twin (`Twin::step`, 1 ms, Gauss–Legendre 4 with its stage solve)
//! at 2, 4 and 8 retained modes, in the free-vibration state after a 3 N·m × 2 s spin-up
//! (hub at ≈ 8.6 rad/s, tip swinging ≈ 0.1 m): the state the node spends its time in.
//!
//! Results (2-core shared machine, load average ≈ 11 from parallel builds; medians):
//! see the project report; absolute numbers swing with load, compare modes side by side.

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
