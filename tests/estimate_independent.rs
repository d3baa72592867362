//! The estimator on independent data (MODEL.md §7): the truth is the full-FEM discretisation
//! of the exact kinematics (`ReducedModel::with_full_fem_basis`, every FEM DOF a coordinate),
//! released from a 3 cm static tip-force deflection and then driven by torque pulses; the
//! filter runs the 4-mode reduced model from rest and sees only the torque and the motor and
//! hub encoders (2e-4 rad Gaussian noise), 5 s at 200 Hz. After 1 s its tip-deflection error
//! must be under 10 % of the true deflection's RMS and the truth inside 3 reported standard
//! deviations in at least 95 % of the samples, while the open-loop reduced model (`simulate`
//! from rest, same torque) is far off; adding the root strain gauge (5e-3 N·m, the default
//! spec) must lower the error and keep the truth inside 3σ. A filter whose Jacobians, process
//! noise or measurement rows were wrong, or whose covariance were overconfident, fails one of
//! these (with a modal process noise five times the default, each mode's scaled by its own tip
//! motion, the gauge raised the error from 0.72 % to 2.7 % of the true RMS, the truth inside
//! 3σ in 73 % of the samples).
//!
//! The gauge halves the error only where the model keeps the modes it reads. At 4 modes it
//! takes the error from 0.44 % to 0.40 %: 3 % of the truth's root moment (0.031 N·m RMS) is in
//! the modes the model drops, six times the gauge's noise (checked here), while the tip
//! deflection has 0.002 % there. A gauge of 1e-3 N·m at 4 modes made it worse (1.9 %, the truth
//! within 3σ in 23 %). At 8 modes (0.0028 N·m dropped) a 1e-3 N·m gauge halves the encoders'
//! 0.22 % to 0.11 %, which is checked.

mod identify_common;

use identify_common::{Gauss, pulses};
use nalgebra::{DMatrix, DVector};
use sff_twin::model::estimator::{Channel, Estimator, EstimatorSettings, Measurement};
use sff_twin::model::{
    ArmParams, Command, Damping, Integrator, ReducedModel, ServoGains, Twin, TwinSettings,
};

const ELEMENTS: usize = 10;
const STEP: f64 = 1e-3;
const RATE: f64 = 200.0;
const DURATION: f64 = 5.0;
const ENCODER_NOISE: f64 = 2e-4;
const TIP_START: f64 = 0.03;

/// One sample of the truth: time, torque held from it, motor and hub angles, root moment
/// and tip deflection.
struct Sample {
    t: f64,
    torque: f64,
    motor: f64,
    hub: f64,
    moment: f64,
    tip: f64,
    /// The FEM coordinates of the link.
    eta: Vec<f64>,
}

/// The full-FEM truth, sampled at 200 Hz.
fn truth() -> Vec<Sample> {
    let arm = ArmParams::default();
    let model = ReducedModel::with_full_fem_basis(&arm, ELEMENTS).unwrap();
    let n = model.flexible_coordinates();
    let d = model.dofs();
    // Static shape under a tip force: Kz z = ψ(L) P, scaled to a 3 cm tip deflection.
    let t = model.tensors();
    let kz = DMatrix::from_row_slice(n, n, t.kz);
    let tip_w = DVector::from_column_slice(t.tip_w);
    let z = kz.lu().solve(&tip_w).unwrap();
    let z = &z * (TIP_START / tip_w.dot(&z));
    // `y = [q, p]`, released at rest (p = 0).
    let mut y = vec![0.0; 2 * d];
    y[2..d].copy_from_slice(z.as_slice());
    let forces = model.damping_forces(&Damping::default()).unwrap();
    let mut integrator = Integrator::new(&model, &forces, STEP).unwrap();
    let per_sample = (1.0 / (RATE * STEP)).round() as usize;
    let samples = (DURATION * RATE).round() as usize + 1;
    let mut out = Vec::with_capacity(samples);
    // The deflection does not depend on the rates.
    let rest = vec![0.0; d];
    for k in 0..samples {
        let time = k as f64 / RATE;
        let torque = pulses(time);
        out.push(Sample {
            t: time,
            torque,
            motor: y[0],
            hub: y[1],
            moment: model.root_moment(&y[2..d]),
            tip: model.tip(&y[..d], &rest).deflection,
            eta: y[2..d].to_vec(),
        });
        for j in 0..per_sample {
            let at = time + j as f64 * STEP;
            integrator
                .advance(&model, &forces, &mut y, torque, at)
                .unwrap();
        }
    }
    out
}

/// The filter's tip-deflection estimates and standard deviations at the samples, with
/// `modes` kept and, when given, the root strain gauge of that noise (N·m; the filter is told
/// it).
fn estimate(truth: &[Sample], modes: usize, gauge: Option<f64>) -> Vec<(f64, f64)> {
    let mut settings = EstimatorSettings::default();
    if let Some(noise) = gauge {
        settings.sensors[2].noise_std = noise;
    }
    let model = ReducedModel::new(&ArmParams::default(), modes, ELEMENTS).unwrap();
    let mut ekf = Estimator::new(model, &Damping::default(), STEP, &settings, 0.0).unwrap();
    let mut gauss = Gauss::new(11);
    let mut out = Vec::with_capacity(truth.len());
    for s in truth {
        let mut m = Measurement::new(s.t)
            .with(
                Channel::MotorAngle,
                s.motor + ENCODER_NOISE * gauss.normal(),
            )
            .with(Channel::HubAngle, s.hub + ENCODER_NOISE * gauss.normal());
        if let Some(noise) = gauge {
            m = m.with(Channel::RootMoment, s.moment + noise * gauss.normal());
        }
        ekf.measure(&m).unwrap();
        ekf.input(s.t, s.torque).unwrap();
        let (o, sd) = ekf.outputs();
        out.push((o.tip_deflection, sd.tip_deflection));
    }
    assert_eq!(ekf.counts().refused(), 0);
    out
}

/// The RMS, over the samples from 1 s on, of the part of the truth's root moment that a model
/// keeping `modes` link modes cannot hold: the truth's FEM coordinates less their
/// mass-orthogonal projection on the first `modes` modes of the link (the reduced model's
/// basis), as a root moment.
fn root_moment_truncation(truth: &[Sample], modes: usize) -> f64 {
    let model = ReducedModel::with_full_fem_basis(&ArmParams::default(), ELEMENTS).unwrap();
    let n = model.flexible_coordinates();
    let t = model.tensors();
    let (kz, mj) = (
        DMatrix::from_row_slice(n, n, t.kz),
        DMatrix::from_row_slice(n, n, t.mj),
    );
    // Mass-normalised modes: with Mj = L Lᵀ, the eigenvectors of L⁻¹ Kz L⁻ᵀ turned by L⁻ᵀ.
    let l_inv = mj.clone().cholesky().unwrap().l().try_inverse().unwrap();
    let eig = (&l_inv * &kz * l_inv.transpose()).symmetric_eigen();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let kept: Vec<DVector<f64>> = order[..modes]
        .iter()
        .map(|&i| l_inv.transpose() * eig.eigenvectors.column(i))
        .collect();
    rms(truth.iter().filter(|s| s.t >= 1.0).map(|s| {
        let mut rest = DVector::from_column_slice(&s.eta);
        let eta = rest.clone();
        for phi in &kept {
            rest -= phi * (phi.transpose() * &mj * &eta)[0];
        }
        model.root_moment(rest.as_slice())
    }))
}

/// The open-loop reduced model: `simulate` from rest with the same torque.
fn open_loop(truth: &[Sample]) -> Vec<f64> {
    let settings = TwinSettings::default();
    let model = ReducedModel::new(&settings.arm, 4, ELEMENTS).unwrap();
    let mut twin =
        Twin::from_model(model, Damping::default(), ServoGains::default(), 1.0 / STEP).unwrap();
    let per_sample = (1.0 / (RATE * STEP)).round() as usize;
    truth
        .iter()
        .map(|s| {
            let tip = twin.outputs().tip_deflection;
            for _ in 0..per_sample {
                twin.step(Command::Torque(s.torque)).unwrap();
            }
            tip
        })
        .collect()
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    (sum / n as f64).sqrt()
}

#[test]
fn the_filter_tracks_the_full_fem_tip_from_the_encoders_and_better_with_the_strain_gauge() {
    let truth = truth();
    let after = |k: usize| truth[k].t >= 1.0;
    let true_rms = rms((0..truth.len()).filter(|&k| after(k)).map(|k| truth[k].tip));
    let error_of = |est: &[(f64, f64)]| {
        rms((0..truth.len())
            .filter(|&k| after(k))
            .map(|k| est[k].0 - truth[k].tip))
    };
    let inside = |est: &[(f64, f64)]| {
        let counted: Vec<bool> = (0..truth.len())
            .filter(|&k| after(k))
            .map(|k| (est[k].0 - truth[k].tip).abs() <= 3.0 * est[k].1)
            .collect();
        counted.iter().filter(|&&b| b).count() as f64 / counted.len() as f64
    };
    let default_gauge = EstimatorSettings::default().sensors[2].noise_std;
    let report = |what: &str, est: &[(f64, f64)]| {
        let (e, i) = (error_of(est), inside(est));
        eprintln!(
            "{what}: RMS error {e:.3e} m ({:.2} % of the true RMS), truth within 3σ in {:.1} %",
            100.0 * e / true_rms,
            100.0 * i
        );
        (e, i)
    };
    eprintln!("true tip deflection RMS after 1 s: {true_rms:.4e} m");
    let (e_enc, in_enc) = report("4 modes, encoders", &estimate(&truth, 4, None));
    let (e_gauge, in_gauge) = report(
        "4 modes, encoders + the default gauge",
        &estimate(&truth, 4, Some(default_gauge)),
    );
    let open: Vec<(f64, f64)> = open_loop(&truth).into_iter().map(|w| (w, 0.0)).collect();
    let e_open = error_of(&open);
    eprintln!(
        "open loop (simulate from rest): RMS error {e_open:.3e} m ({:.1} %)",
        100.0 * e_open / true_rms
    );
    assert!(e_enc < 0.1 * true_rms, "encoders: {e_enc:.3e} m");
    assert!(in_enc >= 0.95, "encoders: truth within 3σ in {in_enc}");
    assert!(e_open > 5.0 * e_enc, "open loop {e_open:.3e} m");
    assert!(
        in_gauge >= 0.95,
        "with the gauge: truth within 3σ in {in_gauge}"
    );
    assert!(
        e_gauge < e_enc,
        "gauge {e_gauge:.3e} m against {e_enc:.3e} m"
    );

    // Why the gauge hardly helps at 4 modes: the truth's root moment holds 3 % of its RMS
    // (0.031 N·m) in the modes the model drops, six times the default gauge's noise, so the
    // filter reads a reading it cannot explain. At 8 modes that part is 0.0028 N·m.
    let (cut4, cut8) = (
        root_moment_truncation(&truth, 4),
        root_moment_truncation(&truth, 8),
    );
    eprintln!("root moment beyond the modes kept: {cut4:.3e} N·m at 4, {cut8:.3e} N·m at 8");
    assert!(
        cut4 > 5.0 * default_gauge && cut8 < default_gauge,
        "{cut4} {cut8}"
    );
    // With 8 modes, where the truncation is below the noise of a 1e-3 N·m gauge (a bridge of
    // 0.24 µε on the default strip), the gauge halves the error of the encoders alone.
    let (e_enc8, in_enc8) = report("8 modes, encoders", &estimate(&truth, 8, None));
    let (e_gauge8, in_gauge8) = report(
        "8 modes, encoders + a 1e-3 N·m gauge",
        &estimate(&truth, 8, Some(1e-3)),
    );
    assert!(
        in_enc8 >= 0.95 && in_gauge8 >= 0.95,
        "{in_enc8} {in_gauge8}"
    );
    assert!(
        e_gauge8 <= 0.5 * e_enc8,
        "8 modes: gauge {e_gauge8:.3e} m against {e_enc8:.3e} m"
    );
}
