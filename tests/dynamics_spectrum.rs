//! Linear regime at rest: after a small torque pulse the tip deflection rings at the retained
//! speed-0 free-motor FEM frequencies (MODEL.md §4.2, §5.2). The basis is built so that the
//! linearisation reproduces those modes exactly and the integrator's phase error at 1 ms is
//! ~1e-5, so each spectral peak must sit within 0.2 % of its FEM value; a wrong mass or
//! stiffness tensor, or a scheme with the implicit midpoint rule's 0.5 % shift, fails here.

mod dynamics_common;

use sff_twin::model::{Command, Twin, TwinSettings};

/// Allowed relative frequency error (brief: 0.2 %).
const FREQUENCY_TOLERANCE: f64 = 2e-3;

#[test]
fn tip_spectrum_peaks_at_the_retained_fem_frequencies() {
    for modes in [2, 4] {
        let settings = TwinSettings {
            modes,
            ..TwinSettings::default()
        };
        let mut twin = Twin::new(&settings).unwrap();
        let rate = settings.physics_rate_hz;
        let mut tip = Vec::new();
        // 0.05 N·m for 1 ms: a broadband kick, ~1e-5 m of tip motion (linear regime).
        for k in 0..(40.0 * rate) as usize {
            let tau = if k == 0 { 0.05 } else { 0.0 };
            twin.step(Command::Torque(tau)).unwrap();
            tip.push(twin.outputs().tip_deflection);
        }
        let peak_abs = tip.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        assert!(peak_abs < 1e-3, "not linear: {peak_abs}");
        for &f in twin.model().retained_frequencies_hz() {
            let measured = dynamics_common::peak_frequency(&tip, rate, 0.95 * f, 1.05 * f);
            eprintln!("modes {modes}: FEM {f:.5} Hz, measured {measured:.5} Hz");
            assert!(
                (measured / f - 1.0).abs() < FREQUENCY_TOLERANCE,
                "FEM {f} Hz, measured {measured} Hz"
            );
        }
    }
}
