//! Helpers shared by the identification tests: seeded Gaussian noise, a pulse excitation, and
//! records sampled from a twin (any model, e.g. the full-FEM basis) at 200 Hz.

#![allow(dead_code)]

use sff_twin::identify::{Output, Record, Series};
use sff_twin::model::{Command, Twin, TwinSettings};

/// Seeded standard normal numbers (xorshift64* and Box–Muller), so a test repeats exactly.
pub(crate) struct Gauss {
    state: u64,
    spare: Option<f64>,
}

impl Gauss {
    pub(crate) fn new(seed: u64) -> Self {
        Self {
            state: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
            spare: None,
        }
    }

    /// Uniform in (0, 1).
    pub(crate) fn uniform(&mut self) -> f64 {
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        let v = self.state.wrapping_mul(0x2545_F491_4F6C_DD1D);
        ((v >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    pub(crate) fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let (u, v) = (self.uniform(), self.uniform());
        let r = (-2.0 * u.ln()).sqrt();
        let a = std::f64::consts::TAU * v;
        self.spare = Some(r * a.sin());
        r * a.cos()
    }
}

/// The pulse excitation of the identification tests: a positive and a negative pulse that
/// bring the arm nearly to rest, then a second, smaller pair at 2.5 s (N·m).
pub(crate) fn pulses(t: f64) -> f64 {
    match t {
        t if (0.1..0.25).contains(&t) => 0.6,
        t if (0.25..0.4).contains(&t) => -0.6,
        t if (2.5..2.6).contains(&t) => -0.4,
        t if (2.6..2.7).contains(&t) => 0.4,
        _ => 0.0,
    }
}

/// Samples `twin` (from rest, physics rate a multiple of `rate`) for `duration` s at `rate`
/// Hz under `torque(t)` held over each sample interval, adding `N(0, σ²)` noise to each listed
/// output.
pub(crate) fn sample(
    mut twin: Twin,
    duration: f64,
    rate: f64,
    torque: impl Fn(f64) -> f64,
    noise: &[(Output, f64)],
    seed: u64,
) -> Record {
    let steps_per_sample = (1.0 / (rate * twin.step_size())).round() as usize;
    let samples = (duration * rate).round() as usize + 1;
    let mut gauss = Gauss::new(seed);
    let mut record = Record {
        torque: Series::default(),
        outputs: noise.iter().map(|(o, _)| (*o, Series::default())).collect(),
    };
    for k in 0..samples {
        let t = k as f64 / rate;
        let tau = torque(t);
        record.torque.time.push(t);
        record.torque.value.push(tau);
        let o = twin.outputs().clone();
        for (i, (out, sigma)) in noise.iter().enumerate() {
            record.outputs[i].1.time.push(t);
            record.outputs[i]
                .1
                .value
                .push(out.of(&o) + sigma * gauss.normal());
        }
        if k + 1 < samples {
            for _ in 0..steps_per_sample {
                twin.step(Command::Torque(tau)).unwrap();
            }
        }
    }
    record
}

/// The arm the CLI fits must find: 6 elements, and joint stiffness, flexural rigidity and
/// payload other than the defaults (42 N·m/rad, 7.1 N·m², 0.42 kg).
pub(crate) fn fitted_arm() -> TwinSettings {
    let mut s = TwinSettings {
        elements: 6,
        ..TwinSettings::default()
    };
    s.arm.joint_stiffness = 42.0;
    s.arm.flexural_rigidity = 7.1;
    s.arm.payload_mass = 0.42;
    s
}
