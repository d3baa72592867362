//! The identification speed target: a 5 s, 200 Hz, 3-parameter fit (joint stiffness, flexural
//! rigidity, payload mass of the default configuration perturbed by 10–20 %, both angles
//! with 2e-4 rad of noise, pulse excitation), from the default values, as `sff_twin
//! identify` runs it. Target: under 2 s on the project's machine.

use criterion::{Criterion, criterion_group, criterion_main};
use sff_twin::config::Config;
use sff_twin::identify::{FitOptions, Output, Record, Series, fit};
use sff_twin::model::{Command, Twin, TwinSettings};

fn pulses(t: f64) -> f64 {
    match t {
        t if (0.1..0.25).contains(&t) => 0.6,
        t if (0.25..0.4).contains(&t) => -0.6,
        t if (2.5..2.6).contains(&t) => -0.4,
        t if (2.6..2.7).contains(&t) => 0.4,
        _ => 0.0,
    }
}

/// 5 s at 200 Hz from the twin `truth`, with seeded N(0, (2e-4)²) on both angles.
fn record(truth: &TwinSettings) -> Record {
    let mut twin = Twin::new(truth).unwrap();
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut uniform = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        ((state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let mut normal = move || {
        let (u, v) = (uniform(), uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let mut rec = Record {
        torque: Series::default(),
        outputs: vec![
            (Output::MotorAngle, Series::default()),
            (Output::HubAngle, Series::default()),
        ],
    };
    for k in 0..=1000 {
        let t = k as f64 / 200.0;
        let tau = pulses(t);
        rec.torque.time.push(t);
        rec.torque.value.push(tau);
        let o = twin.outputs().clone();
        for (i, v) in [o.motor_angle, o.hub_angle].into_iter().enumerate() {
            rec.outputs[i].1.time.push(t);
            rec.outputs[i].1.value.push(v + 2e-4 * normal());
        }
        for _ in 0..5 {
            twin.step(Command::Torque(tau)).unwrap();
        }
    }
    rec
}

fn identify(c: &mut Criterion) {
    let start = Config::default().twin_settings();
    let mut truth = start;
    truth.arm.joint_stiffness *= 1.15;
    truth.arm.flexural_rigidity *= 0.88;
    truth.arm.payload_mass *= 1.2;
    let rec = record(&truth);
    let options = FitOptions {
        parameters: ["joint.stiffness", "link.flexural_rigidity", "payload.mass"]
            .map(String::from)
            .to_vec(),
        ..FitOptions::default()
    };
    let f = fit(&rec, &start, &options).unwrap();
    assert!(f.converged);
    for e in &f.parameters {
        eprintln!("{} = {:.6} ± {:.2e}", e.name, e.value, e.std_error);
    }
    eprintln!("iterations {}", f.iterations);
    let mut group = c.benchmark_group("identify");
    group.sample_size(10);
    group.bench_function("fit_3_parameters_5s_200hz", |b| {
        b.iter(|| fit(&rec, &start, &options).unwrap())
    });
    group.finish();
}

criterion_group!(benches, identify);
criterion_main!(benches);
