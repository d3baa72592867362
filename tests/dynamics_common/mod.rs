//! Helpers shared by the dynamics tests: spectral peak estimation.

#![allow(dead_code)]

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;

/// Hann-windowed magnitude spectrum of `x` sampled at `rate` Hz (zero-padded ×4).
pub(crate) fn spectrum(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let mean = x.iter().sum::<f64>() / n as f64;
    let len = 4 * n.next_power_of_two();
    let mut buf: Vec<Complex<f64>> = (0..len)
        .map(|i| {
            if i < n {
                let w = 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / (n - 1) as f64).cos();
                Complex::new((x[i] - mean) * w, 0.0)
            } else {
                Complex::new(0.0, 0.0)
            }
        })
        .collect();
    FftPlanner::new().plan_fft_forward(len).process(&mut buf);
    buf[..len / 2].iter().map(|c| c.norm()).collect()
}

/// Frequency (Hz) of the largest spectral peak of `x` (sampled at `rate` Hz) within
/// `[lo, hi]` Hz, refined by a parabola through the log-magnitudes of the three top bins.
pub(crate) fn peak_frequency(x: &[f64], rate: f64, lo: f64, hi: f64) -> f64 {
    let mag = spectrum(x);
    let len = 2 * mag.len();
    let df = rate / len as f64;
    let (a, b) = (
        (lo / df).ceil() as usize,
        ((hi / df).floor() as usize).min(mag.len() - 2),
    );
    let k = (a.max(1)..=b)
        .max_by(|&i, &j| mag[i].total_cmp(&mag[j]))
        .expect("non-empty band");
    let (l, c, r) = (mag[k - 1].ln(), mag[k].ln(), mag[k + 1].ln());
    let delta = 0.5 * (l - r) / (l - 2.0 * c + r);
    (k as f64 + delta) * df
}

use nalgebra::DMatrix;
use sff_twin::model::{ArmParams, Centrifugal, FemModel};

/// Flexible natural frequencies (Hz, ascending) of the MODEL.md §4.2 FEM at hub speed
/// `omega` with softening, free motor (`locked_motor = false`, rigid mode dropped) or motor
/// locked; assembled from the link FEM ([`FemModel`]) and solved by Cholesky + symmetric
/// eigen-solve.
pub(crate) fn fem_frequencies(
    arm: &ArmParams,
    elements: usize,
    omega: f64,
    locked_motor: bool,
) -> Vec<f64> {
    let fem = FemModel::new(arm, elements).unwrap();
    let nb = fem.dof_count();
    let kb = fem.beam_stiffness(omega, Centrifugal::StiffeningSoftening);
    let (mb, b) = (fem.mass_beam(), fem.coupling());
    let d = nb + 2;
    let mut m = DMatrix::<f64>::zeros(d, d);
    let mut k = DMatrix::<f64>::zeros(d, d);
    m[(0, 0)] = arm.motor_inertia;
    m[(1, 1)] = fem.hub_side_inertia();
    for i in 0..nb {
        m[(1, 2 + i)] = b[i];
        m[(2 + i, 1)] = b[i];
        for j in 0..nb {
            m[(2 + i, 2 + j)] = mb[(i, j)];
            k[(2 + i, 2 + j)] = kb[(i, j)];
        }
    }
    let kj = arm.joint_stiffness;
    k[(0, 0)] = kj;
    k[(1, 1)] = kj;
    k[(0, 1)] = -kj;
    k[(1, 0)] = -kj;
    let first = usize::from(locked_motor);
    let m = m.view((first, first), (d - first, d - first)).into_owned();
    let k = k.view((first, first), (d - first, d - first)).into_owned();
    let l = m.cholesky().unwrap().l();
    let li = l.try_inverse().unwrap();
    let c = &li * k * li.transpose();
    let c = 0.5 * (&c + c.transpose());
    let mut w2: Vec<f64> = c.symmetric_eigen().eigenvalues.iter().copied().collect();
    w2.sort_by(f64::total_cmp);
    let skip = usize::from(!locked_motor);
    w2[skip..]
        .iter()
        .map(|x| x.max(0.0).sqrt() / std::f64::consts::TAU)
        .collect()
}
