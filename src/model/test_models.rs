//! Reference problems with known answers, shared by the tests and the benches.
//!
//! Each constant or constructor states where its expected value comes from. Not part of the
//! supported API.

use crate::model::ArmParams;

/// Roots `λ = βL` of the clamped-free beam equation `cos λ cosh λ + 1 = 0`, the first four,
/// to 16 significant digits (Blevins, *Formulas for Natural Frequency and Mode Shape*, 1979,
/// Table 8-1: 1.87510407, 4.69409113, 7.85475744, 10.9955407; MODEL.md §4.1 quotes them to
/// 6 digits). `ω = λ² √(EI/ρL⁴)`.
pub const CLAMPED_FREE_BETA_L: [f64; 4] = [
    1.875_104_068_711_961,
    4.694_091_132_974_174,
    7.854_757_438_237_613,
    10.995_540_734_875_467,
];

/// First-mode Southwell coefficient `(ω² − ω0²)/Ω²` of a uniform cantilever rotating about
/// its root (`R = 0`, no tip mass), out-of-plane / stiffening-only model: 1.1935 (Wright,
/// Smith, Thresher & Wang, *J. Appl. Mech.* 49 (1982) 197–202, give 1.1933; Hodges &
/// Rutkowski, *AIAA J.* 19 (1981) 1459–1466, give the same to their precision).
pub const SOUTHWELL_FIRST_MODE: f64 = 1.1935;

/// Band within which a computed first-mode Southwell coefficient must fall around
/// [`SOUTHWELL_FIRST_MODE`]: the two sources differ in the fourth decimal.
pub const SOUTHWELL_TOLERANCE: f64 = 1.0e-3;

/// Element counts of the mesh-convergence test and the frequency bench.
pub const MESHES: [usize; 4] = [10, 20, 40, 80];

/// The project's default arm (1 m × 40 mm × 3 mm aluminium strip, 0.5 kg payload).
pub fn default_arm() -> ArmParams {
    ArmParams::default()
}

/// A uniform cantilever of the default link: hub radius, payload mass and payload inertia
/// all zero, so that the locked-hub answers are the textbook clamped-free ones.
pub fn uniform_cantilever() -> ArmParams {
    ArmParams {
        hub_radius: 0.0,
        payload_mass: 0.0,
        payload_inertia: 0.0,
        ..ArmParams::default()
    }
}

/// The default arm with the payload's rotary inertia removed (`Jp = 0`), so that `Mw = Mb`
/// and the locked-hub softening is the exact shift `ω²_soft = ω²_stiff − Ω²` (MODEL.md §4.2).
pub fn point_payload_arm() -> ArmParams {
    ArmParams {
        payload_inertia: 0.0,
        ..ArmParams::default()
    }
}

/// A very soft link (`EI` 1/600 of the default) on the default arm, for high-speed checks.
pub fn soft_link_arm() -> ArmParams {
    ArmParams {
        flexural_rigidity: 0.01,
        ..ArmParams::default()
    }
}

/// `λ = βL = L (ρ ω² / EI)^{1/4}` for an eigenvalue `ω²` (rad²/s²) of `arm`'s link.
pub fn beta_l(arm: &ArmParams, omega_sq: f64) -> f64 {
    arm.link_length * (arm.mass_per_length * omega_sq / arm.flexural_rigidity).powf(0.25)
}

/// Richardson extrapolation of an `h⁴`-convergent quantity computed with `n1` and `n2`
/// elements: `(n2⁴ q2 − n1⁴ q1) / (n2⁴ − n1⁴)`.
pub fn richardson_h4(n1: usize, q1: f64, n2: usize, q2: f64) -> f64 {
    let (a, b) = ((n1 as f64).powi(4), (n2 as f64).powi(4));
    (b * q2 - a * q1) / (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tabulated_roots_solve_the_characteristic_equation() {
        // cos λ cosh λ + 1 = 0; cosh λ grows to 3e4, so scale the residual by it.
        for l in CLAMPED_FREE_BETA_L {
            let r = l.cos() * l.cosh() + 1.0;
            assert!(r.abs() < 1e-14 * l.cosh(), "λ = {l}: {r}");
        }
    }

    #[test]
    fn richardson_removes_an_h4_term() {
        let q = |n: usize| 2.0 + 3.0 / (n as f64).powi(4);
        assert!((richardson_h4(10, q(10), 20, q(20)) - 2.0).abs() < 1e-15);
    }
}
