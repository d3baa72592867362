//! FEM natural-frequency solve (MODEL.md §4.2), assembly included: `FemModel::new` plus the
//! five lowest free-motor frequencies at Ω = 20 rad/s with softening, for the default arm at
//! 10/20/40/80 elements; and, as a group of its own, the exact roots (MODEL.md §4.1) of the
//! default arm, free motor, five modes.
//!
//! `spectrum` counts eigenvalues by `LDLᵀ` inertia of the banded-plus-arrow `K − σM` and
//! refines them by Rayleigh-quotient iteration, `O(N)` per step; it replaced a dense `O(N³)`
//! eigen-decomposition with all eigenvectors (still used by `modes`).
//!
//! Results (criterion medians, `cargo bench --bench frequencies`, 2-core shared machine with
//! parallel builds running; absolute times swing with the load, so the dense and banded rows
//! of 2026-12-13 were measured back to back, load average 4–5, and the instruction counts
//! (callgrind, per `new` + `spectrum`) are the repeatable comparison):
//!
//! | date, solver            | N = 10 | N = 20 | N = 40 | N = 80  | exact   |
//! |-------------------------|--------|--------|--------|---------|---------|
//! | 2026-12-13 dense, load ≈ 10 | 213 µs | 429 µs | 2.0 ms | 12.8 ms |     |
//! | 2026-12-13 dense        | 66 µs  | 240 µs | 971 µs | 5.10 ms |         |
//! | 2026-12-13 banded       | 58 µs  | 108 µs | 229 µs | 420 µs  | 30 µs   |
//! | dense, instructions     | 0.54 M | 1.86 M | 8.03 M | 40.6 M  |         |
//! | banded, instructions    | 0.37 M | 0.63 M | 1.35 M | 2.47 M  |         |

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use sff_twin::model::test_models::{MESHES, default_arm};
use sff_twin::model::{ArmParams, Boundary, Centrifugal, FemModel, exact_spectrum};

fn fem_solve(c: &mut Criterion) {
    let arm = default_arm();
    let mut group = c.benchmark_group("fem_spectrum_free_motor");
    for n in MESHES {
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| {
            b.iter(|| {
                let model = FemModel::new(black_box(&arm), n).expect("valid default arm");
                model
                    .spectrum(
                        black_box(20.0),
                        Boundary::FreeMotor,
                        Centrifugal::StiffeningSoftening,
                        5,
                    )
                    .expect("valid request")
            })
        });
    }
    group.finish();
}

fn exact_solve(c: &mut Criterion) {
    let arm = ArmParams::default();
    let mut group = c.benchmark_group("exact_spectrum_free_motor");
    group.bench_function("5_modes", |b| {
        b.iter(|| {
            exact_spectrum(
                black_box(&arm),
                Boundary::FreeMotor,
                Centrifugal::Stiffening,
                5,
            )
            .expect("valid default arm")
        })
    });
    group.finish();
}

criterion_group!(benches, fem_solve, exact_solve);
criterion_main!(benches);
