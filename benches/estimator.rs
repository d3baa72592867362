//! The estimator's cost per 1 kHz tick (`src/model/estimator/`), default arm (4 modes) and
//! default [`EstimatorSettings`], against the plain physics step it is built on, measured in
//! the same run:
//!
//! - `estimator_tick/twin_step`: one `Twin::step` (the baseline: what the filter's transition
//!   repeats `4d + 3 = 27` times per prediction);
//! - `estimator_tick/predict`: one prediction step (`advance_to` one physics step: `Φ`, `F`
//!   and `G` by central differences, `P ← F P Fᵀ + Q`, the checkpoint);
//! - `estimator_tick/encoders`: prediction and the update with both encoders (`measure` at
//!   the next grid point);
//! - `estimator_tick/all_sensors`: prediction and the update with every channel (encoders,
//!   root moment, both accelerometer axes: `4d + 1` more evaluations of the accelerations).
//!
//! The state is that of `benches/step.rs`: 2 s at 3 N·m then 0.5 s free (hub at ≈ 8.6 rad/s,
//! tip swinging ≈ 0.1 m), the filter having followed the spin-up on both encoders, so its
//! covariance is the converged one. Each tick uses the next of 1000 precomputed free-motion
//! readings (the default sensors' noise, seed 11); after the 1000th the filter is put back
//! to its state at the first (`set_state`, 1 in 1000 ticks), so every sample measures the
//! same stretch of motion on a converged filter whatever the iteration count. Before the
//! benches a counting allocator checks that no tick allocates once the filter's history is
//! full (the filter allocates only for a step to a stamp between grid points, which these
//! ticks never take).
//!
//! 2026-12-22, `scripts/bench --no-rt` twice on the 2-core machine while another build ran
//! (load average ≈ 2.5, then ≈ 3), criterion medians:
//!
//! | tick | first run | ratio to `twin_step` | second run | ratio |
//! |---|---|---|---|---|
//! | `twin_step` | 1.38 µs | 1× | 1.66 µs | 1× |
//! | `predict` | 61.7 µs | 45× | 75.3 µs | 45× |
//! | `encoders` | 70.1 µs | 51× | 80.7 µs | 48× |
//! | `all_sensors` | 106 µs | 77× | 104 µs | 62× |
//!
//! The prediction is 27 transitions at ≈ 2.3 µs each, more than a `Twin::step`: each starts
//! from velocities (momenta formed, velocities formed at the end) and forgets the stage
//! predictor, so that it is a function of `(x, τ)` alone, where `Twin::step` predicts its
//! stages from the previous step's. The filterpy EKF of
//! the same filter (`benches/baseline/ekf.py`) took 36.6 / 36.8 ms (prediction / with the
//! encoders) in the first run, 37.4 / 37.6 ms in the second: 594× / 524× and 497× / 465×.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::DMatrix;
use sff_twin::model::estimator::{Channel, Estimator, EstimatorSettings, Measurement};
use sff_twin::model::{Command, SensorSuite, Twin, TwinSettings};

/// Counts allocations, to check that a tick makes none.
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Spin-up torque (N·m) and steps, then free steps: the state of `benches/step.rs`.
const SPIN_UP: (f64, usize) = (3.0, 2000);
const FREE: usize = 500;
/// Free-motion readings each tick cycles through.
const READINGS: usize = 1000;

/// Which channels a tick's measurement carries.
#[derive(Debug, Clone, Copy)]
enum Update {
    None,
    Encoders,
    All,
}

/// A converged filter in the bench state and the readings of the motion that follows.
struct Ticks {
    filter: Estimator,
    x0: Vec<f64>,
    p0: DMatrix<f64>,
    /// Sensor readings (noisy) after each free step from the bench state.
    readings: Vec<[f64; 5]>,
    next: usize,
    /// Grid points since `start`: stamps are `start + k h` exactly, as the filter steps.
    k: u64,
    start: f64,
    step: f64,
}

impl Ticks {
    /// The default twin in the bench state, and the filter that followed it there.
    fn spun_up() -> (Twin, Self) {
        let mut twin = Twin::new(&TwinSettings::default()).expect("default arm builds");
        let ticks = Self::follow(&mut twin);
        (twin, ticks)
    }

    fn follow(twin: &mut Twin) -> Self {
        let settings = EstimatorSettings::default();
        let mut filter = Estimator::for_twin(twin, &settings).expect("default estimator");
        let mut sensors = SensorSuite::new(settings.sensors, 11).expect("default sensors");
        let h = twin.step_size();
        let start = twin.time();
        let mut k = 0usize;
        let mut sense = |twin: &mut Twin| {
            let exact = twin.readings().expect("finite");
            let r = sensors.observe(twin.time(), &exact);
            [
                r.motor_angle,
                r.hub_angle,
                r.root_moment,
                r.tip_acceleration[0],
                r.tip_acceleration[1],
            ]
        };
        for i in 0..SPIN_UP.1 + FREE {
            let tau = if i < SPIN_UP.1 { SPIN_UP.0 } else { 0.0 };
            filter.input(start + k as f64 * h, tau).expect("in order");
            twin.step(Command::Torque(tau)).expect("finite");
            k += 1;
            let r = sense(twin);
            let m = Measurement::new(start + k as f64 * h)
                .with(Channel::MotorAngle, r[0])
                .with(Channel::HubAngle, r[1]);
            filter.measure(&m).expect("used");
        }
        let mut free = twin.clone();
        let readings = (0..READINGS)
            .map(|_| {
                free.step(Command::Torque(0.0)).expect("finite");
                sense(&mut free)
            })
            .collect();
        Self {
            x0: filter.state().to_vec(),
            p0: filter.covariance().clone(),
            filter,
            readings,
            next: 0,
            k: k as u64,
            start,
            step: h,
        }
    }

    /// One tick: the prediction to the next grid point, and the update with `update`'s
    /// channels of the next reading.
    fn tick(&mut self, update: Update) {
        if self.next == READINGS {
            self.filter
                .set_state(&self.x0, &self.p0)
                .expect("finite state");
            self.next = 0;
        }
        let r = self.readings[self.next];
        self.next += 1;
        self.k += 1;
        let stamp = self.start + self.k as f64 * self.step;
        let m = Measurement::new(stamp);
        let m = match update {
            Update::None => {
                self.filter.advance_to(stamp).expect("finite");
                return;
            }
            Update::Encoders => m
                .with(Channel::MotorAngle, r[0])
                .with(Channel::HubAngle, r[1]),
            Update::All => Channel::ALL
                .into_iter()
                .fold(m, |m, c| m.with(c, r[c.index()])),
        };
        std::hint::black_box(self.filter.measure(&m).expect("used"));
    }
}

fn bench_ticks(c: &mut Criterion) {
    for update in [Update::None, Update::Encoders, Update::All] {
        // A fresh filter, not a clone: a clone's queues start at their length, not at the
        // capacity the filter reserved, and grow back once.
        let (_, mut probe) = Ticks::spun_up();
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for _ in 0..2 * READINGS {
            probe.tick(update);
        }
        let allocated = ALLOCATIONS.load(Ordering::Relaxed) - before;
        assert_eq!(
            allocated,
            0,
            "{update:?}: {allocated} allocations in {} ticks",
            2 * READINGS
        );
    }
    eprintln!("no allocation in {} ticks of each kind", 2 * READINGS);
    let mut group = c.benchmark_group("estimator_tick");
    let (mut twin, _) = Ticks::spun_up();
    group.bench_function("twin_step", |b| {
        b.iter(|| twin.step(Command::Torque(0.0)).expect("finite"))
    });
    for (name, update) in [
        ("predict", Update::None),
        ("encoders", Update::Encoders),
        ("all_sensors", Update::All),
    ] {
        let (_, mut t) = Ticks::spun_up();
        group.bench_function(name, |b| b.iter(|| t.tick(update)));
    }
    group.finish();
}

criterion_group!(benches, bench_ticks);
criterion_main!(benches);
