//! FEM natural-frequency solve (MODEL.md §4.2), assembly included: `FemModel::new` plus the
//! five lowest free-motor frequencies at Ω = 20 rad/s with softening, for the default arm at
//! 10/20/40/80 elements. The cost is the dense `O(N³)` eigen-decomposition of the
//! `(2N+1)`-dimensional deflated pencil.
//!
//! Results (criterion medians, `cargo bench --bench frequencies`, 2-core shared machine under
//! a load average of ≈ 10 from parallel builds, so absolute times are pessimistic; compare
//! ratios within one run):
//!
//! | date       | N = 10 | N = 20 | N = 40 | N = 80  |
//! |------------|--------|--------|--------|---------|
//! | 2026-12-13 | 213 µs | 429 µs | 2.0 ms | 12.8 ms |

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
