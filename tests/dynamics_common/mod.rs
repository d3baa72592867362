//! Helpers shared by the dynamics tests: spectral peak estimation, and the FEM frequencies
//! the peaks are compared with.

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

use sff_twin::model::{ArmParams, Boundary, Centrifugal, FemModel};

/// Flexible natural frequencies (Hz, ascending) of the MODEL.md §4.2 FEM at hub speed
/// `omega` with softening, free motor (`locked_motor = false`, rigid mode deflated) or motor
/// locked: the library's own [`FemModel::modes`], the reference the simulated spectra are
/// measured against.
pub(crate) fn fem_frequencies(
    arm: &ArmParams,
    elements: usize,
    omega: f64,
    locked_motor: bool,
) -> Vec<f64> {
    let boundary = if locked_motor {
        Boundary::LockedMotor
    } else {
        Boundary::FreeMotor
    };
    let modes = FemModel::new(arm, elements)
        .unwrap()
        .modes(omega, boundary, Centrifugal::StiffeningSoftening)
        .unwrap();
    assert!(modes.stable, "FEM unstable at Ω = {omega} rad/s");
    modes.frequencies_hz()
}
