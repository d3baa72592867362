//! One physics step of the twin (`Twin::step`, 1 ms, Gauss–Legendre 4 with its stage solve)
//! at 2, 4 and 8 retained modes, in the free-vibration state after a 3 N·m × 2 s spin-up
//! (hub at ≈ 8.6 rad/s, tip swinging ≈ 0.1 m): the state the node spends its time in.
//!
//! Earlier results, 2026-12-13, 2-core shared machine under load average ≈ 10–12 from parallel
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
//! Fixed-size evaluation kernel (the quartic tensor re-laid by its contracted index, the
//! quartic part of `M_zz` and the `Hz` of `M_θθ` from one contraction, an unrolled Cholesky),
//! fixed-size stage solve and Gauss–Jordan refresh, and an AVX2 build of those paths with
//! bit-identical results. Instructions per `Twin::step` in the bench state (callgrind, mean
//! over the measured steps; the new bench also counts iterations and refreshes over the 1000
//! free steps after the spin-up), before → after:
//!
//! | modes | instructions per step | iterations per step | refreshes per 1000 steps |
//! |---|---|---|---|
//! | 2 | 41.5k → 9.1k (4.6×) | 6.20 | 20 |
//! | 4 | 96–102k → 26.5k (3.8×) | 6.31 | 41 |
//! | 8 | 1060k → 546k (1.9×) | 18.06 | 21 |
//!
//! Criterion medians, before and after binaries run back to back twice (before, after,
//! before, after) at load average ≈ 2–3:
//!
//! | modes | before | after | steps/s after |
//! |---|---|---|---|
//! | 2 | 3.46, 3.45 µs | 1.51, 1.56 µs | ≈ 6.5e5 |
//! | 4 | 10.4, 9.85 µs | 3.58, 3.30 µs | ≈ 2.9e5 |
//! | 8 | 103, 104 µs | 54.2, 54.6 µs | ≈ 1.8e4 |
//!
//! `scripts/bench --no-rt` in the same session: 2.8 µs per step at 4 modes, 75× the numpy
//! fixed-step RK4 loop (45× before); `sff_twin simulate --duration 60 --torque pulse:3:2`
//! 0.31–0.37 s wall (0.61 s for the build before).
//!
//! 2026-12-18, `scripts/bench` on an otherwise idle machine: `twin_step/4_modes` 2.9–3.05 µs,
//! `node_tick/step_and_messages` (the same step of the default twin, its sample, the three
//! state messages built and CDR-serialized) 3.25 µs, so the loop thread's own work per 1 kHz
//! tick is 0.33 % of the period; the rest of the node's CPU is the middleware.
//!
//! 2026-12-18, the stage solve in the velocity form (no factorisation per evaluation, a
//! `2d`-unknown Newton system, each stage's correction scaled by its own mass matrix, a cubic
//! predictor; see the integrator's module doc). Criterion medians, the binaries before and
//! after run back to back twice on an otherwise idle machine:
//!
//! | modes | iterations per step | refreshes per 1000 steps | before | after |
//! |---|---|---|---|---|
//! | 2 | 6.20 → 3.31 | 20 → 0 | 1.09, 1.08 µs | 450, 465 ns |
//! | 4 | 6.31 → 3.76 | 41 → 0 | 2.91, 2.93 µs | 1.43, 1.45 µs |
//! | 8 | 18.06 → 12.52 | 21 → 8 | 50.6, 55.3 µs | 34.6, 35.0 µs |
//!
//! The outputs' `q̇ = M⁻¹p` on the AVX2 build as well: 4 modes 1.416 → 1.39 µs. With it,
//! `scripts/bench --no-rt`: 1.42 µs per step at 4 modes (7.1e5 steps/s), 92× the numpy
//! fixed-step RK4 loop; `node_tick` 1.76 µs; `simulate --duration 60` 0.09–0.13 s.
//!
//! The quartic tensor on index pairs (`Y` and the quartic force's `B` each a 10 × 10 sum of
//! scaled rows at 4 modes instead of the 4⁴ contraction and its two follow-ups), back to back
//! twice against the build before: 2 modes 461, 458 → 464, 458 ns; 4 modes 1.66, 1.42 →
//! 1.30, 1.29 µs; 8 modes 34.3, 37.8 → 21.1, 21.2 µs. `scripts/bench --no-rt` after it:
//! 1.33 µs at 4 modes (7.5e5 steps/s), 92× the numpy loop (122 µs that run), `node_tick`
//! 1.57 µs.
//!
//! After the pair form the step was at 7.5e5 steps/s. One model evaluation cost 46 ns on its
//! own (before the pair form) (throughput; 7.5 per step, 0.35 µs); the rest of the step is the
//! iteration's dependent chain. Tried and measured slower: the correction `N R` with two or
//! four partial sums (1.44 → 1.59–1.78 µs), the stage inverse mass matrices formed explicitly
//! instead of two triangular solves, the error loops unrolled by hand (no change), the
//! sub-step compiled for AVX-512 (1.09 → 1.66 µs). A Jacobian refresh whenever a step needs
//! more than 3 iterations lowers them to 3.30 but costs ≈ 2 µs each (301 per 1000 steps).
//!
//! Then, in a profile (`perf record -e cpu-clock`) the stage factors' Cholesky (square root
//! and reciprocal on the dependent chain) took ≈ 17 % of the step and `f64::max` in the error
//! measure ≈ 10 %: the stage factors became `L D Lᵀ`, the maxima one comparison each, the
//! forces reuse `(Mw − G)z` and `Yz` from `M_θθ`, the stopping rule lost its two divisions
//! (4 modes 1.34 → 1.08 µs, the same 3.76 iterations, bit-identical maxima); `p₁` is formed
//! through the corrected stage momenta (more accurate, no slower); the first sub-step's
//! stage predictor goes through the step's start velocity, which the integrator now forms for
//! the twin's outputs (3.76 → 3.22 iterations). Criterion medians, the build before all of
//! these and after run back to back twice on an otherwise idle machine:
//!
//! | modes | iterations per step | refreshes per 1000 steps | before | after |
//! |---|---|---|---|---|
//! | 2 | 3.31 → 3.00 | 0 → 0 | 534, 457 ns | 466, 395 ns |
//! | 4 | 3.76 → 3.22 | 0 → 0 | 1.365, 1.308 µs | 983, 956 ns |
//! | 8 | 12.61 → 12.04 | 11 → 5 | 21.7, 23.6 µs | 19.1, 19.4 µs |
//! | `node_tick` | | | 1.59, 1.61 µs | 1.39, 1.25 µs |
//!
//! `scripts/bench --no-rt` three times after: 0.93, 0.94, 1.19 µs per step at 4 modes
//! (1.08e6, 1.06e6, 8.4e5 steps/s; the numpy loop 128, 119, 185 µs in the same runs: 139×,
//! 126×, 156×); `simulate --duration 60 --torque pulse:3:2` 0.06–0.08 s.

use criterion::{Criterion, criterion_group, criterion_main};
use sff_twin::config::Config;
use sff_twin::model::{Command, Twin, TwinSettings};
use sff_twin::ros::rt::protocol::{Plant, build_sensors, build_twin};
use sff_twin::ros::state::StateFrames;

/// The bench state: `modes` retained, 2 s at 3 N·m then 0.5 s free. Prints the iterations
/// and Jacobian refreshes per step over the next 1000 free steps (on a copy).
fn spun_up(modes: usize) -> Twin {
    let settings = TwinSettings {
        modes,
        ..TwinSettings::default()
    };
    let mut twin = Twin::new(&settings).expect("default arm builds");
    for k in 0..2500 {
        let tau = if k < 2000 { 3.0 } else { 0.0 };
        twin.step(Command::Torque(tau)).expect("finite");
    }
    let mut probe = twin.clone();
    let (mut iterations, mut refreshes) = (0usize, 0usize);
    for _ in 0..1000 {
        probe.step(Command::Torque(0.0)).expect("finite");
        let r = probe.last_step_report();
        iterations += r.iterations;
        refreshes += r.refreshes;
    }
    eprintln!(
        "{modes} modes: {:.2} iterations per step, {refreshes} refreshes per 1000 steps",
        iterations as f64 / 1000.0
    );
    twin
}

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("twin_step");
    for modes in [2usize, 4, 8] {
        // Built on first use, so that a name filter skips the other sizes' spin-up.
        let mut twin: Option<Twin> = None;
        group.bench_function(format!("{modes}_modes"), |b| {
            let twin = twin.get_or_insert_with(|| spun_up(modes));
            b.iter(|| twin.step(Command::Torque(0.0)).expect("finite"))
        });
    }
    group.finish();
}

/// The node's per-tick work at the default 1 kHz physics and publish rates, without the
/// transport: one physics step of the default twin (4 modes) as the loop drives it, its
/// outputs read in place as the loop reads them, the sensors read (the state's accelerations
/// on the twin's workspace, the readings, and the sensors' noise, quantization and hold, as the
/// loop's `SensorSuite` does at each publish instant), the four state messages built and
/// serialized to CDR (what the middleware's `write` does next on the loop thread, before the
/// send buffer).
fn bench_node_tick(c: &mut Criterion) {
    let cfg = Config::load(None, &[]).expect("the embedded default configuration");
    let mut plant = build_twin(&cfg).expect("the default twin");
    let mut sensors = build_sensors(&cfg).expect("the default sensors");
    for _ in 0..2000 {
        Plant::step(&mut plant, Command::Torque(3.0)).expect("finite");
    }
    let frames = StateFrames::of(&cfg);
    let mut bytes: Vec<u8> = Vec::with_capacity(1024);
    let mut group = c.benchmark_group("node_tick");
    group.bench_function("step_and_messages", |b| {
        b.iter(|| {
            Plant::step(&mut plant, Command::Torque(0.0)).expect("finite");
            let exact = Plant::readings(&mut plant).expect("finite");
            let sensed = sensors.observe(Plant::time(&plant), &exact);
            let m = frames.messages(Plant::outputs(&plant), &sensed, None);
            bytes.clear();
            cdr_encoding::to_writer::<_, byteorder::LittleEndian, _>(&mut bytes, &m.joint_states)
                .expect("cdr");
            cdr_encoding::to_writer::<_, byteorder::LittleEndian, _>(&mut bytes, &m.tip_deflection)
                .expect("cdr");
            cdr_encoding::to_writer::<_, byteorder::LittleEndian, _>(&mut bytes, &m.tip_position)
                .expect("cdr");
            cdr_encoding::to_writer::<_, byteorder::LittleEndian, _>(&mut bytes, &m.sensors)
                .expect("cdr");
            std::hint::black_box(bytes.len())
        })
    });
    group.finish();
}

criterion_group!(benches, bench_step, bench_node_tick);
criterion_main!(benches);
