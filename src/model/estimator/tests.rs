//! Unit tests of the estimator's pieces: the transition and its Jacobians, the measurement
//! rows, the linear case against the exact Kalman filter, late measurements against the
//! in-order run, and the refusals.

use nalgebra::{DMatrix, DVector};

use super::transition::Transition;
use super::*;
use crate::model::{ArmParams, Command, Damping, Integrator, ReducedModel, Twin, TwinSettings};

/// A twin of the default arm after 0.3 s of 2 N·m and 0.05 s of −1 N·m from rest: the hub
/// turning, the link bent and vibrating.
fn moving_twin() -> Twin {
    let mut twin = Twin::new(&TwinSettings {
        damping: Damping {
            link_damping_ratio: 0.01,
            joint_damping: 0.01,
            motor_friction: 0.002,
        },
        ..TwinSettings::default()
    })
    .unwrap();
    for k in 0..350 {
        twin.step(Command::Torque(if k < 300 { 2.0 } else { -1.0 }))
            .unwrap();
    }
    twin
}

fn state_of(twin: &Twin) -> Vec<f64> {
    let mut x = twin.coordinates().to_vec();
    x.extend_from_slice(twin.velocities());
    x
}

fn transition_of(twin: &Twin, settings: &EstimatorSettings) -> Transition {
    Transition::new(
        twin.model().clone(),
        &twin.damping(),
        twin.step_size(),
        settings,
    )
    .unwrap()
}

/// Largest `|a − b|` over the entries, relative to the largest `|b|`.
fn relative_difference(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / scale)
        .fold(0.0, f64::max)
}

#[test]
fn the_transition_is_the_twin_s_step() {
    let mut twin = moving_twin();
    let mut transition = transition_of(&twin, &EstimatorSettings::default());
    let mut x = state_of(&twin);
    transition
        .advance(&mut x, 0.7, twin.step_size(), 0.0)
        .unwrap();
    twin.step(Command::Torque(0.7)).unwrap();
    let stepped = state_of(&twin);
    // The twin's stage solve starts from its predictor, the transition's cold: both stop at
    // the solve's round-off, 1e-13 of each block.
    let diff = relative_difference(&x, &stepped);
    assert!(
        diff < 1e-11,
        "transition against the twin's step: {diff:.2e}"
    );
    // The same state gives the same bits, whatever was stepped before.
    let mut again = state_of(&moving_twin());
    transition
        .advance(&mut again, 0.7, twin.step_size(), 0.0)
        .unwrap();
    assert_eq!(again, x);
}

#[test]
fn f_and_g_agree_with_differences_of_ten_times_the_step() {
    let twin = moving_twin();
    let mut transition = transition_of(&twin, &EstimatorSettings::default());
    let x0 = state_of(&twin);
    let s = x0.len();
    let h = twin.step_size();
    let (mut f, mut g) = (DMatrix::zeros(s, s), vec![0.0; s]);
    let mut x = x0.clone();
    transition
        .linearise(&mut x, 0.5, h, 0.0, &mut f, &mut g)
        .unwrap();
    let mut plain = x0.clone();
    transition.advance(&mut plain, 0.5, h, 0.0).unwrap();
    assert_eq!(
        x, plain,
        "the linearisation steps the state as the transition does"
    );
    let scale = transition.scale().to_vec();
    let mut phi = |x: &[f64], tau: f64| {
        let mut y = x.to_vec();
        transition.advance(&mut y, tau, h, 0.0).unwrap();
        y
    };
    let big = 10.0 * transition::RELATIVE_STEP;
    let mut worst = 0.0f64;
    for j in 0..s {
        let eps = big * x0[j].abs().max(scale[j]);
        let (mut plus, mut minus) = (x0.clone(), x0.clone());
        plus[j] += eps;
        minus[j] -= eps;
        let (p, m) = (phi(&plus, 0.5), phi(&minus, 0.5));
        let col: Vec<f64> = (0..s).map(|i| (p[i] - m[i]) / (2.0 * eps)).collect();
        let ours: Vec<f64> = (0..s).map(|i| f[(i, j)]).collect();
        worst = worst.max(relative_difference(&ours, &col));
    }
    let eps = big * 0.5;
    let (p, m) = (phi(&x0, 0.5 + eps), phi(&x0, 0.5 - eps));
    let col: Vec<f64> = (0..s).map(|i| (p[i] - m[i]) / (2.0 * eps)).collect();
    let g_diff = relative_difference(&g, &col);
    eprintln!("F against a 10x step: {worst:.2e} of a column; G: {g_diff:.2e}");
    // Central differences: the stage solve's 1e-13 of a block over ε (1e-6 of an entry at
    // the filter's step), truncation O(ε²) below it even at ten times the step.
    assert!(
        worst < 1e-5 && g_diff < 1e-5,
        "F {worst:.2e}, G {g_diff:.2e}"
    );
}

#[test]
fn measurement_rows_are_the_readings_and_their_differences() {
    let twin = moving_twin();
    let transition = transition_of(&twin, &EstimatorSettings::default());
    let model = twin.model();
    let forces = transition.forces().clone();
    let x = state_of(&twin);
    let s = x.len();
    let d = s / 2;
    let mut mm = super::measurement::MeasurementModel::new(model);
    let (mut h, mut jac) = ([0.0; CHANNELS], DMatrix::zeros(CHANNELS, s));
    mm.evaluate(
        model,
        &forces,
        &x,
        0.4,
        &Channel::ALL,
        transition.scale(),
        &mut h,
        &mut jac,
    )
    .unwrap();
    let qddot = model.accelerations(&x[..d], &x[d..], 0.4, &forces).unwrap();
    let r = model.readings(&x[..d], &x[d..], &qddot);
    let expected = [
        r.motor_angle,
        r.hub_angle,
        r.root_moment,
        r.tip_acceleration[0],
        r.tip_acceleration[1],
    ];
    for k in 0..CHANNELS {
        assert!(
            (h[k] - expected[k]).abs() <= 1e-12 * expected[k].abs().max(1.0),
            "{}: {} vs {}",
            Channel::ALL[k].name(),
            h[k],
            expected[k]
        );
    }
    // The accelerometer's rows against differences of ten times the step.
    let scale = transition.scale();
    for k in 3..CHANNELS {
        let mut col = vec![0.0; s];
        for j in 0..s {
            let eps = 10.0 * transition::RELATIVE_STEP * x[j].abs().max(scale[j]);
            let read = |sign: f64| {
                let mut y = x.clone();
                y[j] += sign * eps;
                let a = model.accelerations(&y[..d], &y[d..], 0.4, &forces).unwrap();
                model.readings(&y[..d], &y[d..], &a).tip_acceleration[k - 3]
            };
            col[j] = (read(1.0) - read(-1.0)) / (2.0 * eps);
        }
        let ours: Vec<f64> = (0..s).map(|j| jac[(k, j)]).collect();
        let diff = relative_difference(&ours, &col);
        eprintln!(
            "{}: H against a 10x step {diff:.2e}",
            Channel::ALL[k].name()
        );
        assert!(diff < 1e-4, "{}: {diff:.2e}", Channel::ALL[k].name());
    }
}

/// The exact Gauss–Legendre map of `ẋ = A x + b τ` over `m` sub-steps of `h/m`: `(Φ, γ)`
/// with `x⁺ = Φ x + γ τ`.
fn gauss_legendre_linear(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    h: f64,
    m: usize,
) -> (DMatrix<f64>, DVector<f64>) {
    let s = a.nrows();
    let hs = h / m as f64;
    let r3 = 3f64.sqrt() / 6.0;
    let coef = [[0.25, 0.25 - r3], [0.25 + r3, 0.25]];
    // Stages kᵢ = A(x + hs Σⱼ aᵢⱼ kⱼ) + b τ: [I − hs (coef ⊗ A)] k = [A x + bτ; A x + bτ].
    let mut lhs = DMatrix::<f64>::identity(2 * s, 2 * s);
    for (i, row) in coef.iter().enumerate() {
        for (j, c) in row.iter().enumerate() {
            for r in 0..s {
                for col in 0..s {
                    lhs[(i * s + r, j * s + col)] -= hs * c * a[(r, col)];
                }
            }
        }
    }
    let inv = lhs.try_inverse().unwrap();
    let sub = |x: &DVector<f64>, tau: f64| -> DVector<f64> {
        let f = a * x + b * tau;
        let mut rhs = DVector::zeros(2 * s);
        rhs.rows_mut(0, s).copy_from(&f);
        rhs.rows_mut(s, s).copy_from(&f);
        let k = &inv * rhs;
        x + (k.rows(0, s) + k.rows(s, s)) * (0.5 * hs)
    };
    let run = |x0: DVector<f64>, tau: f64| (0..m).fold(x0, |x, _| sub(&x, tau));
    let columns: Vec<DVector<f64>> = (0..s)
        .map(|j| {
            run(
                DVector::from_fn(s, |k, _| if k == j { 1.0 } else { 0.0 }),
                0.0,
            )
        })
        .collect();
    let phi = DMatrix::from_fn(s, s, |i, j| columns[j][i]);
    let gamma = run(DVector::zeros(s), 1.0);
    (phi, gamma)
}

#[test]
fn in_the_linear_regime_the_filter_is_the_exact_kalman_filter() {
    // Amplitudes of 1e-6 (rad, m): the model's nonlinear terms are ~1e-6 of the linear ones,
    // so the EKF must match the Kalman filter of the linearised arm, stepped by the same
    // Gauss–Legendre scheme, to that order.
    let arm = ArmParams::default();
    let model = ReducedModel::new(&arm, 4, 10).unwrap();
    let settings = EstimatorSettings::default();
    let h = 1e-3;
    let mut ekf = Estimator::new(model.clone(), &Damping::default(), h, &settings, 0.0).unwrap();
    let d = model.dofs();
    let s = 2 * d;
    let (m0, k0) = model.linearised(0.0);
    let minv = m0.clone().try_inverse().unwrap();
    let mut a = DMatrix::zeros(s, s);
    a.view_mut((0, d), (d, d))
        .copy_from(&DMatrix::identity(d, d));
    a.view_mut((d, 0), (d, d)).copy_from(&(-(&minv * &k0)));
    let b = DVector::from_fn(s, |i, _| if i >= d { minv[(i - d, 0)] } else { 0.0 });
    let forces = model.damping_forces(&Damping::default()).unwrap();
    let substeps = Integrator::new(&model, &forces, h).unwrap().base_substeps();
    let (phi, gamma) = gauss_legendre_linear(&a, &b, h, substeps);
    let transition = Transition::new(model.clone(), &Damping::default(), h, &settings).unwrap();
    // The readings' rows: θm, θ and the root moment EI ψ''(0)ᵀ z.
    let mut rows = DMatrix::zeros(3, s);
    rows[(0, 0)] = 1.0;
    rows[(1, 1)] = 1.0;
    for i in 0..d - 2 {
        let mut z = vec![0.0; d - 2];
        z[i] = 1.0;
        rows[(2, 2 + i)] = model.root_moment(&z);
    }
    let r = DMatrix::from_diagonal(&DVector::from_vec(vec![
        settings.variance(Channel::MotorAngle),
        settings.variance(Channel::HubAngle),
        settings.variance(Channel::RootMoment),
    ]));
    let mut x = DVector::<f64>::zeros(s);
    let mut p = ekf.covariance().clone();
    let tau = 1e-4;
    ekf.input(0.0, tau).unwrap();
    for k in 1..=100 {
        let t = k as f64 * h;
        x = &phi * &x + &gamma * tau;
        p = &phi * &p * phi.transpose();
        transition.add_process_noise(&mut p, gamma.as_slice(), h);
        if k % 5 == 0 {
            let y = DVector::from_vec(vec![
                1e-6 * (20.0 * t).sin(),
                -1e-6 * (13.0 * t).cos(),
                3e-5 * (31.0 * t).sin(),
            ]);
            let m = Measurement::new(t)
                .with(Channel::MotorAngle, y[0])
                .with(Channel::HubAngle, y[1])
                .with(Channel::RootMoment, y[2]);
            let innovation = ekf.measure(&m).unwrap();
            let nu = &y - &rows * &x;
            let sc = &rows * &p * rows.transpose() + &r;
            let gain = &p * rows.transpose() * sc.clone().try_inverse().unwrap();
            let ia = DMatrix::<f64>::identity(s, s) - &gain * &rows;
            x += &gain * &nu;
            p = &ia * &p * ia.transpose() + &gain * &r * gain.transpose();
            let nis = (nu.transpose() * sc.try_inverse().unwrap() * &nu)[0];
            assert!(
                (innovation.nis / nis - 1.0).abs() < 1e-4,
                "t = {t}: NIS {} vs {nis}",
                innovation.nis
            );
        }
    }
    ekf.advance_to(100.0 * h).unwrap();
    // Differences in units of the standard deviations: `|Δxᵢ|/σᵢ`, `|ΔPᵢⱼ|/(σᵢσⱼ)`.
    let sigma: Vec<f64> = (0..s).map(|i| p[(i, i)].sqrt()).collect();
    let dx = (0..s)
        .map(|i| (ekf.state()[i] - x[i]).abs() / sigma[i])
        .fold(0.0, f64::max);
    let dp = (0..s)
        .flat_map(|i| (0..s).map(move |j| (i, j)))
        .map(|(i, j)| (ekf.covariance()[(i, j)] - p[(i, j)]).abs() / (sigma[i] * sigma[j]))
        .fold(0.0, f64::max);
    eprintln!("EKF against the exact Kalman filter: state {dx:.2e} σ, covariance {dp:.2e} σσ");
    // Measured 5e-11 σ and 1.5e-9 σσ: the differences' error against the model's 1e-6
    // nonlinearity at these amplitudes.
    assert!(
        dx < 1e-7 && dp < 1e-7,
        "state {dx:.2e}, covariance {dp:.2e}"
    );
}

/// Angle readings every 5 ms and root-moment readings every 10 ms of a twin under a pulse,
/// with their stamps.
fn readings_of_a_pulse() -> Vec<(Measurement, Measurement, f64)> {
    let mut twin = Twin::new(&TwinSettings::default()).unwrap();
    let mut out = Vec::new();
    for k in 0..60 {
        let t = twin.time();
        let tau = if k < 20 { 0.5 } else { 0.0 };
        let q = twin.coordinates();
        let angles = Measurement::new(t)
            .with(Channel::MotorAngle, q[0] + 1e-4 * (k as f64).sin())
            .with(Channel::HubAngle, q[1] - 1e-4 * (k as f64).cos());
        let moment = Measurement::new(t).with(
            Channel::RootMoment,
            twin.model().root_moment(&q[2..]) + 2e-3 * (3.0 * k as f64).sin(),
        );
        out.push((angles, moment, tau));
        for _ in 0..5 {
            twin.step(Command::Torque(tau)).unwrap();
        }
    }
    out
}

fn default_filter() -> Estimator {
    let model = ReducedModel::new(&ArmParams::default(), 4, 10).unwrap();
    Estimator::new(
        model,
        &Damping::default(),
        1e-3,
        &EstimatorSettings::default(),
        0.0,
    )
    .unwrap()
}

#[test]
fn late_measurements_give_the_in_order_result() {
    let data = readings_of_a_pulse();
    let mut in_order = default_filter();
    for (angles, moment, tau) in &data {
        in_order.measure(angles).unwrap();
        in_order.measure(moment).unwrap();
        in_order.input(angles.stamp, *tau).unwrap();
    }
    // The strain gauge's readings arrive 20 ms (four angle samples) late.
    let mut late = default_filter();
    for (k, (angles, _, tau)) in data.iter().enumerate() {
        late.measure(angles).unwrap();
        if k >= 4 {
            let innovation = late.measure(&data[k - 4].1).unwrap();
            assert!(innovation.late);
        }
        late.input(angles.stamp, *tau).unwrap();
    }
    for (_, moment, _) in &data[data.len() - 4..] {
        late.measure(moment).unwrap();
    }
    let end = in_order.time().max(late.time());
    in_order.advance_to(end).unwrap();
    late.advance_to(end).unwrap();
    // Every strain-gauge reading but the last (stamped at the filter's time) came late.
    assert_eq!(late.counts().late, data.len() - 1);
    assert_eq!(late.counts().used, in_order.counts().used);
    assert_eq!(late.state(), in_order.state(), "the same state, to the bit");
    assert_eq!(late.covariance(), in_order.covariance());
}

#[test]
fn refused_measurements_are_counted_and_change_nothing() {
    let data = readings_of_a_pulse();
    let mut ekf = default_filter();
    for (angles, _, tau) in &data[..30] {
        ekf.measure(angles).unwrap();
        ekf.input(angles.stamp, *tau).unwrap();
    }
    let (x, p, t) = (ekf.state().to_vec(), ekf.covariance().clone(), ekf.time());
    let now = data[29].0.stamp;
    let cases = [
        (
            Measurement::new(now).with(Channel::RootMoment, f64::NAN),
            Refusal::NonFinite,
        ),
        (
            Measurement::new(f64::INFINITY).with(Channel::RootMoment, 0.0),
            Refusal::NonFinite,
        ),
        (Measurement::new(now), Refusal::Empty),
        // Older than the 0.1 s history.
        (
            Measurement::new(now - 0.12).with(Channel::RootMoment, 0.0),
            Refusal::BeyondHorizon,
        ),
        // The hub angle at `now` is already in.
        (
            Measurement::new(now).with(Channel::HubAngle, 0.0),
            Refusal::Stale,
        ),
        // A reading so far off its NIS overflows.
        (
            Measurement::new(now).with(Channel::RootMoment, 1e300),
            Refusal::Numerical,
        ),
    ];
    for (m, want) in cases {
        assert_eq!(ekf.measure(&m), Err(want), "{m:?}");
        assert_eq!(ekf.state(), &x[..]);
        assert_eq!(ekf.covariance(), &p);
        assert_eq!(ekf.time(), t);
    }
    let c = ekf.counts();
    assert_eq!(
        (
            c.non_finite,
            c.empty,
            c.beyond_horizon,
            c.stale,
            c.numerical
        ),
        (2, 1, 1, 1, 1)
    );
    assert_eq!(c.refused(), 6);
    // It keeps running: a late reading within the history is still used.
    let late = Measurement::new(now - 0.05).with(Channel::RootMoment, 0.0);
    assert!(ekf.measure(&late).unwrap().late);
    assert!(ekf.state().iter().all(|v| v.is_finite()));
}

#[test]
fn the_covariance_stays_symmetric_and_positive_and_the_outputs_match_it() {
    // Encoders a thousand times finer than the process noise drives: the plain update
    // `(I − KH)P` loses positive definiteness to round-off here; the Joseph form must not.
    let mut settings = EstimatorSettings::default();
    settings.sensors[0].noise_std = 1e-9;
    settings.sensors[1].noise_std = 1e-9;
    let model = ReducedModel::new(&ArmParams::default(), 4, 10).unwrap();
    let mut ekf = Estimator::new(model, &Damping::default(), 1e-3, &settings, 0.0).unwrap();
    for (angles, _, tau) in readings_of_a_pulse() {
        ekf.measure(&angles).unwrap();
        ekf.input(angles.stamp, tau).unwrap();
    }
    let p = ekf.covariance().clone();
    assert_eq!(p, p.transpose());
    let eigen = p.clone().symmetric_eigen().eigenvalues;
    let largest = eigen.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let smallest = eigen.iter().fold(f64::INFINITY, |m, v| m.min(*v));
    assert!(smallest >= -1e-12 * largest, "eigenvalues {eigen}");
    // The tip deflection is linear in z: its standard deviation is √(ψ(L)ᵀ P_zz ψ(L)).
    let tip = ekf.model().tensors().tip_w.to_vec();
    let n = tip.len();
    let var: f64 = (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| tip[i] * p[(2 + i, 2 + j)] * tip[j])
        .sum();
    let (estimate, sd) = ekf.outputs();
    assert!(estimate.tip_deflection.is_finite());
    assert!(
        (sd.tip_deflection / var.sqrt() - 1.0).abs() < 1e-6,
        "{} vs {}",
        sd.tip_deflection,
        var.sqrt()
    );
}

#[test]
fn the_filter_runs_at_every_mode_count() {
    // The initial uncertainty and the process noise are shared among the modes as a static
    // load and a distributed force share among unit-mass modes. Given per mode as a tip
    // deflection instead, the high modes of a 6- or 8-mode filter (little tip motion, large
    // curvature) started far out, and encoder readings that disagree with rest (here the hub
    // 0.03 rad off, as when a deflected link is released) sent them into states whose
    // predictions diverged.
    let data = readings_of_a_pulse();
    for modes in [1, 2, 3, 6, 8] {
        let model = ReducedModel::new(&ArmParams::default(), modes, 10).unwrap();
        let settings = EstimatorSettings::default();
        let mut ekf = Estimator::new(model, &Damping::default(), 1e-3, &settings, 0.0).unwrap();
        for (angles, _, tau) in &data {
            let hub = angles.values[Channel::HubAngle.index()].unwrap();
            let shifted = angles.with(Channel::HubAngle, hub - 0.03);
            ekf.measure(&shifted).unwrap();
            ekf.input(angles.stamp, *tau).unwrap();
        }
        let (estimate, sd) = ekf.outputs();
        assert!(
            estimate.tip_deflection.is_finite() && sd.tip_deflection.is_finite(),
            "{modes} modes"
        );
        assert_eq!(ekf.counts().refused(), 0, "{modes} modes");
    }
}

#[test]
fn a_driver_s_stamps_give_the_same_estimates_at_any_epoch() {
    // A driver's readings: angles at 200 Hz with up to ±0.2 ms of jitter (between grid
    // points: partial steps), the strain gauge's 20 ms late, the torque at the angles' stamps;
    // stamped in ns from 1970, 1e6 s, the present (2026-12-24) and 2100-01-01, on a time
    // base at the first stamp.
    let data = readings_of_a_pulse();
    let jitter = |k: usize| ((k * 7919) % 400_001) as i64 - 200_000;
    let run = |epoch_ns: i64| {
        let stamp = |k: usize, m: &Measurement| {
            epoch_ns + 123_456_789 + (m.stamp * 1e9).round() as i64 + jitter(k)
        };
        let base = TimeBase::at(stamp(0, &data[0].0));
        let mut ekf = default_filter();
        let mut out = Vec::new();
        for (k, (angles, _, tau)) in data.iter().enumerate() {
            let t = base.seconds(stamp(k, angles));
            let angles = Measurement {
                stamp: t,
                ..*angles
            };
            out.push(ekf.measure(&angles).unwrap().values);
            if k >= 4 {
                let moment = &data[k - 4].1;
                let late = Measurement {
                    stamp: base.seconds(stamp(k - 4, moment)),
                    ..*moment
                };
                let innovation = ekf.measure(&late).unwrap();
                assert!(innovation.late);
                out.push(innovation.values);
            }
            ekf.input(t, *tau).unwrap();
        }
        let (o, sd) = ekf.outputs();
        (
            out,
            o.tip_deflection,
            sd.tip_deflection,
            ekf.state().to_vec(),
        )
    };
    let reference = run(0);
    assert!(
        reference.1.abs() > 1e-4,
        "the link is bent: {}",
        reference.1
    );
    let worst = std::cell::Cell::new(0.0f64);
    let close = |a: f64, b: f64, scale: f64| {
        let off = (a - b).abs() / b.abs().max(scale);
        worst.set(worst.get().max(off));
        off <= 1e-9
    };
    for epoch_s in [1_000_000_i64, 1_798_070_400, 4_102_444_800] {
        let r = run(epoch_s * 1_000_000_000);
        assert_eq!(r.0.len(), reference.0.len());
        for (a, b) in r.0.iter().zip(&reference.0) {
            assert!(
                a.iter().zip(b).all(|(x, y)| close(*x, *y, 1e-6)),
                "{a:?} {b:?}"
            );
        }
        assert!(close(r.1, reference.1, 1e-9) && close(r.2, reference.2, 1e-12));
        assert!(
            r.3.iter()
                .zip(&reference.3)
                .all(|(x, y)| close(*x, *y, 1e-9))
        );
    }
    eprintln!(
        "estimates from four epochs: largest relative difference {:e}",
        worst.get()
    );
    // The same stamps as f64 seconds since 1970, as the filter once took them, are 0.24 µs
    // apart at the present epoch: every step is one of another length.
    let t0 = 1_798_070_400.0_f64 + 0.123_456_789;
    assert_ne!((t0 + 0.005) - t0, 0.005);
}
