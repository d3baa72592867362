//! An arm the twin did not simulate, for the verdict tests: the full-FEM discretisation of the
//! exact kinematics (`ReducedModel::with_full_fem_basis`, every FEM DOF a coordinate) of a
//! given arm, released from a 3 cm static tip-force deflection and driven by a seeded train of
//! torque pulse pairs, sampled at 200 Hz with its two encoders' Gaussian noise; and the
//! 4-mode filter of the default arm beside it, told the true noise, fed the way shadow mode
//! feeds it (each reading at its stamp, the torque from the same instant on).

#![allow(dead_code, reason = "each test binary uses a different part")]

use nalgebra::{DMatrix, DVector};
use sff_twin::model::estimator::{
    Agreement, Channel, Estimator, EstimatorSettings, Innovation, Measurement, NisMonitor,
};
use sff_twin::model::{ArmParams, Damping, DampingForces, Integrator, ReducedModel};

use crate::identify_common::Gauss;

/// FEM elements of the truth (20 link coordinates), as in `tests/estimate_independent.rs`.
pub(crate) const ELEMENTS: usize = 10;
/// FEM elements of the quicker truth of the tests that run in CI (12 link coordinates: its
/// highest mode is 2.8 times lower, so the integrator sub-steps that much less).
pub(crate) const QUICK_ELEMENTS: usize = 6;
/// The truth's integration step and the filter's, s.
pub(crate) const STEP: f64 = 1e-3;
/// The encoders' rate, Hz.
pub(crate) const RATE: f64 = 200.0;
/// The encoders' noise, rad.
pub(crate) const ENCODER_NOISE: f64 = 2e-4;
/// The initial tip deflection, m.
pub(crate) const TIP_START: f64 = 0.03;

/// A train of torque pulse pairs: from `first` s on, one pair every `period` s on average
/// (each gap drawn in [0.8, 1.2] times it), each a pulse of an amplitude drawn in
/// [0.05, 0.15] N·m and a sign drawn, for a duration drawn in [0.08, 0.16] s, then the
/// opposite pulse for as long. The lightly damped link keeps ringing between the pairs: at a
/// tip deflection of 3–5 cm RMS over the first 2 min, but the pairs' random phases build the
/// energy up, to 10–30 cm past 3 min (and the hub turns by radians).
#[derive(Debug, Clone)]
pub(crate) struct Pulses {
    /// `(start, duration, amplitude)` of each pair.
    pairs: Vec<(f64, f64, f64)>,
}

impl Pulses {
    pub(crate) fn new(first: f64, period: f64, duration: f64, seed: u64) -> Self {
        let mut rng = Gauss::new(seed);
        let mut pairs = Vec::new();
        let mut t = first;
        while t < duration {
            let amplitude = 0.05 + 0.1 * rng.uniform();
            let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
            let width = 0.08 + 0.08 * rng.uniform();
            pairs.push((t, width, sign * amplitude));
            t += period * (0.8 + 0.4 * rng.uniform());
        }
        Self { pairs }
    }

    /// The torque at `t`, N·m.
    pub(crate) fn torque(&self, t: f64) -> f64 {
        let i = self.pairs.partition_point(|p| p.0 <= t);
        if i == 0 {
            return 0.0;
        }
        let (start, width, amplitude) = self.pairs[i - 1];
        if t < start + width {
            amplitude
        } else if t < start + 2.0 * width {
            -amplitude
        } else {
            0.0
        }
    }

    /// Whether a pulse is on at `t`.
    pub(crate) fn on(&self, t: f64) -> bool {
        self.torque(t) != 0.0
    }

    /// The first pulse's start, s.
    pub(crate) fn first(&self) -> f64 {
        self.pairs.first().map_or(f64::INFINITY, |p| p.0)
    }
}

/// One 200 Hz sample of the truth: time, the torque held from it, the true motor and hub
/// angles, the tip deflection, and the two noisy encoder readings.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample {
    pub(crate) t: f64,
    pub(crate) torque: f64,
    pub(crate) motor: f64,
    pub(crate) hub: f64,
    pub(crate) tip: f64,
    pub(crate) motor_read: f64,
    pub(crate) hub_read: f64,
}

/// The full-FEM truth of `arm`, stepped at [`STEP`] and sampled at [`RATE`], handed sample by
/// sample to `each` (so an hour needs no hour of samples in memory).
pub(crate) struct Truth {
    model: ReducedModel,
    forces: DampingForces,
    integrator: Integrator,
    y: Vec<f64>,
    rest: Vec<f64>,
    k: usize,
    noise: Gauss,
}

impl Truth {
    /// The truth of `arm` on `elements` FEM elements, its encoder noise from `noise_seed`.
    pub(crate) fn new(arm: &ArmParams, elements: usize, noise_seed: u64) -> Self {
        let model = ReducedModel::with_full_fem_basis(arm, elements).unwrap();
        let n = model.flexible_coordinates();
        let d = model.dofs();
        // Static shape under a tip force: Kz z = ψ(L) P, scaled to the initial deflection.
        let t = model.tensors();
        let kz = DMatrix::from_row_slice(n, n, t.kz);
        let tip_w = DVector::from_column_slice(t.tip_w);
        let z = kz.lu().solve(&tip_w).unwrap();
        let z = &z * (TIP_START / tip_w.dot(&z));
        let mut y = vec![0.0; 2 * d];
        y[2..d].copy_from_slice(z.as_slice());
        let forces = model.damping_forces(&Damping::default()).unwrap();
        let integrator = Integrator::new(&model, &forces, STEP).unwrap();
        Self {
            model,
            forces,
            integrator,
            y,
            rest: vec![0.0; d],
            k: 0,
            noise: Gauss::new(noise_seed),
        }
    }

    /// The next sample under `torque(t)`, then the arm stepped to the one after.
    pub(crate) fn next(&mut self, torque: &impl Fn(f64) -> f64) -> Sample {
        let d = self.model.dofs();
        let t = self.k as f64 / RATE;
        let tau = torque(t);
        let s = Sample {
            t,
            torque: tau,
            motor: self.y[0],
            hub: self.y[1],
            tip: self.model.tip(&self.y[..d], &self.rest).deflection,
            motor_read: self.y[0] + ENCODER_NOISE * self.noise.normal(),
            hub_read: self.y[1] + ENCODER_NOISE * self.noise.normal(),
        };
        let per_sample = (1.0 / (RATE * STEP)).round() as usize;
        for j in 0..per_sample {
            self.integrator
                .advance(
                    &self.model,
                    &self.forces,
                    &mut self.y,
                    tau,
                    t + j as f64 * STEP,
                )
                .unwrap();
        }
        self.k += 1;
        s
    }
}

/// The filter of the default arm (4 modes, the default elements) told the true encoder noise,
/// with its monitor.
pub(crate) struct Follower {
    pub(crate) ekf: Estimator,
    pub(crate) monitor: NisMonitor,
}

impl Follower {
    pub(crate) fn new(monitor: NisMonitor) -> Self {
        let mut settings = EstimatorSettings::default();
        settings.sensors[0].noise_std = ENCODER_NOISE;
        settings.sensors[1].noise_std = ENCODER_NOISE;
        let model = ReducedModel::new(&ArmParams::default(), 4, 40).unwrap();
        let ekf = Estimator::new(model, &Damping::default(), STEP, &settings, 0.0).unwrap();
        Self { ekf, monitor }
    }

    /// Uses one sample's readings and torque; the innovation, the agreement after it, and the
    /// estimated tip deflection with its standard deviation.
    pub(crate) fn take(&mut self, s: &Sample) -> (Innovation, Agreement, f64, f64) {
        let m = Measurement::new(s.t)
            .with(Channel::MotorAngle, s.motor_read)
            .with(Channel::HubAngle, s.hub_read);
        let innovation = self.ekf.measure(&m).unwrap();
        let agreement = self
            .monitor
            .push(innovation.stamp, innovation.nis, innovation.len);
        self.ekf.input(s.t, s.torque).unwrap();
        let (o, sd) = self.ekf.outputs();
        (innovation, agreement, o.tip_deflection, sd.tip_deflection)
    }
}

/// The true values of a sample as stored: `t, torque, motor, hub, tip`.
const STORED: usize = 5;

/// Writes `seconds` of the truth of `arm` on `elements` FEM elements under `pulses` to `path` (little-endian `f64` rows
/// of `t, torque, motor, hub, tip`, the true values), flushed every 10 s of motion.
pub(crate) fn store(
    path: &std::path::Path,
    arm: &ArmParams,
    elements: usize,
    pulses: &Pulses,
    seconds: f64,
) {
    use std::io::Write;
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut truth = Truth::new(arm, elements, 1);
    for k in 0..(seconds * RATE).round() as usize {
        let s = truth.next(&|t| pulses.torque(t));
        for v in [s.t, s.torque, s.motor, s.hub, s.tip] {
            out.write_all(&v.to_le_bytes()).unwrap();
        }
        if k % 2000 == 1999 {
            out.flush().unwrap();
        }
    }
    out.flush().unwrap();
}

/// The samples stored at `path` (whole rows only), with encoder noise of seed `seed` added.
pub(crate) fn load(path: &std::path::Path, seed: u64) -> Vec<Sample> {
    let bytes = std::fs::read(path).unwrap();
    let mut noise = Gauss::new(seed);
    bytes
        .chunks_exact(8 * STORED)
        .map(|row| {
            let v: Vec<f64> = row
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect();
            Sample {
                t: v[0],
                torque: v[1],
                motor: v[2],
                hub: v[3],
                tip: v[4],
                motor_read: v[2] + ENCODER_NOISE * noise.normal(),
                hub_read: v[3] + ENCODER_NOISE * noise.normal(),
            }
        })
        .collect()
}
