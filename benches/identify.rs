//! The identification speed target: a 5 s, 200 Hz, 3-parameter fit (joint stiffness, flexural
//! rigidity, payload mass of the default configuration perturbed by 10–20 %, both angles
//! with 2e-4 rad of noise, pulse excitation), from the default values, as `sff_twin
//! identify` runs it. Target: under 2 s on the project's machine.
//!
//! Before timing, the bench writes the problem (settings, start values, the record, the start
//! model's tensors and this fit's estimates) to `$CARGO_TARGET_TMPDIR/identify_problem.json`,
//! the input of the `scipy.optimize.least_squares` baseline `benches/baseline/identify.py`
//! (`scripts/bench_identify` runs both and compares them).
//!
//! Results (criterion medians of 10 fits, 2-core AMD EPYC VM, shared with other builds):
//!
//! | date | median | conditions |
//! |---|---|---|
//! | 2026-12-21 | 0.74 s | load average ≈ 2 |
//! | 2026-12-21 | 1.02 s | beside another build (load ≈ 4) |
//! | 2026-12-21 | 1.36 s | beside the scipy baseline (192 s median, 142× slower) |
//! | 2026-12-21 | 3.66 s | beside the baseline and a build, 33 % steal time |

use criterion::{Criterion, criterion_group, criterion_main};
use serde_json::json;
use sff_twin::config::Config;
use sff_twin::identify::{Fit, FitOptions, Output, Record, Series, fit};
use sff_twin::model::{ArmParams, Command, ReducedModel, Twin, TwinSettings};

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

fn arm_json(a: &ArmParams) -> serde_json::Value {
    json!({
        "link_length": a.link_length,
        "flexural_rigidity": a.flexural_rigidity,
        "mass_per_length": a.mass_per_length,
        "hub_radius": a.hub_radius,
        "hub_inertia": a.hub_inertia,
        "motor_inertia": a.motor_inertia,
        "joint_stiffness": a.joint_stiffness,
        "payload_mass": a.payload_mass,
        "payload_inertia": a.payload_inertia,
    })
}

/// Writes the problem and this fit's answer for the baseline (see the module docs).
fn write_problem(start: &TwinSettings, truth: &TwinSettings, rec: &Record, f: &Fit) {
    let model = ReducedModel::new(&start.arm, start.modes, start.elements).unwrap();
    let t = model.tensors();
    let doc = json!({
        "arm": arm_json(&start.arm),
        "truth": arm_json(&truth.arm),
        "modes": start.modes,
        "elements": start.elements,
        "physics_rate_hz": start.physics_rate_hz,
        "record": {
            "t_s": rec.torque.time,
            "torque_Nm": rec.torque.value,
            "motor_angle_rad": rec.outputs[0].1.value,
            "hub_angle_rad": rec.outputs[1].1.value,
        },
        "start_model": {
            "retained_hz": model.retained_frequencies_hz(),
            "j0": t.j0, "c": t.c, "mw_minus_g": t.mw_minus_g, "mj": t.mj, "kz": t.kz,
            "s3": t.s3, "q4": t.q4,
        },
        "ours": {
            "parameters": f.parameters.iter().map(|e| json!({
                "name": e.name, "value": e.value, "std_error": e.std_error,
            })).collect::<Vec<_>>(),
            "initial_angle": f.initial.angle,
            "horizons": f.horizons,
            "noise": f.noise.iter().map(|(_, s, _)| *s).collect::<Vec<_>>(),
            "iterations": f.iterations,
        },
    });
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("identify_problem.json");
    std::fs::write(&path, serde_json::to_string(&doc).unwrap()).unwrap();
    eprintln!("problem written to {}", path.display());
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
    write_problem(&start, &truth, &rec, &f);
    let mut group = c.benchmark_group("identify");
    group.sample_size(10);
    group.bench_function("fit_3_parameters_5s_200hz", |b| {
        b.iter(|| fit(&rec, &start, &options).unwrap())
    });
    group.finish();
}

criterion_group!(benches, identify);
criterion_main!(benches);
