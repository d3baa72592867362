//! Measured order of the Gauss–Legendre integrator on the full nonlinear model: a 3 N·m,
//! 0.2 s spin-up then free motion to t = 0.5 s, at physics steps 1, 1/2 and 1/4 ms against a
//! 1/32 ms reference. The error must fall by ~2⁴ per halving (order 4); a first- or
//! second-order defect (a mis-set Butcher coefficient, a stage solve stopped early) fails.

use sff_twin::model::{Command, Twin, TwinSettings};

fn final_state(rate: f64) -> Vec<f64> {
    let settings = TwinSettings {
        physics_rate_hz: rate,
        ..TwinSettings::default()
    };
    let mut twin = Twin::new(&settings).unwrap();
    let steps = (0.5 * rate).round() as usize;
    let on = (0.2 * rate).round() as usize;
    for k in 0..steps {
        twin.step(Command::Torque(if k < on { 3.0 } else { 0.0 }))
            .unwrap();
    }
    let mut s = twin.coordinates().to_vec();
    s.extend_from_slice(twin.velocities());
    s
}

#[test]
fn order_is_four() {
    let reference = final_state(32_000.0);
    let err = |rate: f64| {
        final_state(rate)
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
            .fold(0.0, f64::max)
    };
    let e: Vec<f64> = [1000.0, 2000.0, 4000.0].into_iter().map(err).collect();
    let p1 = (e[0] / e[1]).log2();
    let p2 = (e[1] / e[2]).log2();
    eprintln!("errors {e:?}, observed orders {p1:.2}, {p2:.2}");
    assert!((3.6..4.4).contains(&p1), "order {p1}");
    assert!((3.6..4.4).contains(&p2), "order {p2}");
}
