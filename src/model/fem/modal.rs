//! Natural frequencies and mode shapes of the rotating arm from the FEM model (MODEL.md §4.2).
//!
//! At steady hub speed `Ω` the linearised arm obeys `M q̈ + K(Ω) q = 0` over
//! `q = [θm, θ, η]`, with (MODEL.md §4.2)
//!
//! ```text
//! M = | Jm  0   0  |      K(Ω) = |  k  −k   0                  |
//!     | 0   J0  bᵀ |             | −k   k   0                  |
//!     | 0   b   Mb |             |  0   0   Kb + Ω²(G − ε Mw)  |
//! ```
//!
//! and each [`Boundary`] keeps a subset of the coordinates: free motor all of `q`; locked
//! motor `[θ, η]`; rigid joint `[θ, η]` with `θm ≡ θ` (inertia `J0 + Jm`, no spring); locked
//! hub `η` only ([`FemModel::system`], the one place these matrices are built). The natural
//! frequencies are the roots of the generalised symmetric-definite eigenproblem
//! $K x = \omega^2 M x$, solved densely by [`solve_symmetric_definite`] for
//! [`FemModel::modes`]. Where the boundary leaves the arm free to turn (free motor, rigid
//! joint) the rigid-body mode `r` (`θm = θ = 1`, `η = 0`; `K r = 0` exactly at every `Ω`,
//! since the beam block acts on `η` only and the spring on `θm − θ`) is deflated
//! analytically.
//!
//! `K(Ω)` restricted to the flexible subspace is positive definite exactly when every `ω²` is
//! positive (Sylvester's law of inertia); otherwise the answer is flagged `stable: false` and
//! only the positive `ω²` give frequencies. For a valid arm (`R ≥ 0`) this does not happen:
//! `G − Mw` is positive semi-definite on clamped fields, since
//! `∫P̂ w'² ds ≥ ∫ρ w² ds + mp w(L)²` whenever `w(0) = 0` (the rotating-string bound, equality
//! only for the rigid rotation `w ∝ s`, which the clamp excludes), so `K(Ω)` stays positive
//! definite at every speed, with or without softening. The flag guards the general solver.
//!
//! [`FemModel::spectrum`] needs eigenvalues only and takes the banded Sturm-count path of
//! `pencil.rs` instead, `O(N)` per step; a case that path cannot certify is answered by the
//! dense solve.

use faer::Mat;

use crate::model::fem::pencil::ArrowPencil;
use crate::model::linalg::solve_symmetric_definite;
use crate::model::params::check_hub_speed;
use crate::model::{Boundary, Centrifugal, FemModel, Method, ModelError, Spectrum};

/// The system matrices of one boundary variant, over its own coordinates.
///
/// Coordinates (subsets of `q = [θm, θ, η]`): free motor `[θm, θ, η]`; locked motor
/// `[θ, η]`; rigid joint `[θ, η]` (with `θm ≡ θ`); locked hub `η`.
#[derive(Debug, Clone)]
pub struct SystemMatrices {
    /// Boundary the matrices are for.
    pub boundary: Boundary,
    /// Mass matrix `M` over the boundary's coordinates (kg·m² / kg·m / kg entries).
    pub mass: Mat<f64>,
    /// Stiffness matrix `K(Ω)` over the boundary's coordinates.
    pub stiffness: Mat<f64>,
}

impl SystemMatrices {
    /// Number of angle coordinates ahead of `η` in this boundary's layout.
    fn angles(&self) -> usize {
        angle_count(self.boundary)
    }

    /// The rigid-body mode (unnormalised) where the boundary has one.
    pub fn rigid_body_mode(&self) -> Option<Vec<f64>> {
        let n = self.mass.nrows();
        let mut r = vec![0.0; n];
        match self.boundary {
            Boundary::FreeMotor => {
                r[0] = 1.0;
                r[1] = 1.0;
            }
            Boundary::RigidJoint => r[0] = 1.0,
            Boundary::LockedMotor | Boundary::LockedHub => return None,
        }
        Some(r)
    }

    /// Maps a vector over this boundary's coordinates to the full `q = [θm, θ, η]` layout:
    /// locked angles are 0, the rigid joint sets `θm = θ`.
    ///
    /// # Panics
    /// If `x` does not have this boundary's coordinate count.
    #[track_caller]
    pub fn to_full(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.mass.nrows(), "coordinate count");
        let a = self.angles();
        let eta = &x[a..];
        let (theta_m, theta) = match self.boundary {
            Boundary::FreeMotor => (x[0], x[1]),
            Boundary::LockedMotor => (0.0, x[0]),
            Boundary::RigidJoint => (x[0], x[0]),
            Boundary::LockedHub => (0.0, 0.0),
        };
        let mut q = Vec::with_capacity(eta.len() + 2);
        q.push(theta_m);
        q.push(theta);
        q.extend_from_slice(eta);
        q
    }

    /// Restricts a full-layout `q = [θm, θ, η]` to this boundary's coordinates (drops the
    /// locked angles; the rigid joint keeps `θ`).
    ///
    /// # Panics
    /// If `q` is shorter than 2.
    #[track_caller]
    pub fn from_full(&self, q: &[f64]) -> Vec<f64> {
        assert!(q.len() >= 2, "q must hold θm and θ");
        match self.boundary {
            Boundary::FreeMotor => q.to_vec(),
            Boundary::LockedMotor | Boundary::RigidJoint => q[1..].to_vec(),
            Boundary::LockedHub => q[2..].to_vec(),
        }
    }
}

fn angle_count(boundary: Boundary) -> usize {
    match boundary {
        Boundary::FreeMotor => 2,
        Boundary::LockedMotor | Boundary::RigidJoint => 1,
        Boundary::LockedHub => 0,
    }
}

/// Natural modes of the arm at one hub speed, for one boundary and centrifugal model.
#[derive(Debug, Clone)]
pub struct ModalSolution {
    /// Hub speed Ω in rad/s.
    pub hub_speed_rad_s: f64,
    /// Drive-side boundary condition.
    pub boundary: Boundary,
    /// Centrifugal model.
    pub centrifugal: Centrifugal,
    /// Number of link elements of the FEM model.
    pub elements: usize,
    /// `false` when `K(Ω)` restricted to the flexible subspace is not positive definite
    /// (some `ω² ≤ 0`: buckling / divergence at this speed).
    pub stable: bool,
    /// Flexible-mode eigenvalues `ω²` in rad²/s², ascending; all `> 0` iff `stable`.
    pub omega_sq: Vec<f64>,
    /// Flexible mode shapes, one column per entry of `omega_sq`, in the full layout
    /// `q = [θm, θ, η]` (`2N + 2` rows; locked angles 0, rigid joint `θm = θ`). They are
    /// normalised by the free-motor mass matrix of MODEL.md §4.2, which for every boundary
    /// equals the boundary's own mass on these vectors: `xᵢᵀ M xⱼ = δᵢⱼ`.
    pub vectors: Mat<f64>,
    /// The rigid-body mode `[1, 1, 0, …]/√(J0 + Jm)` in the same layout and normalisation
    /// (free motor, rigid joint); `None` for the locked boundaries.
    pub rigid_body: Option<Vec<f64>>,
}

impl ModalSolution {
    /// Natural frequencies `√ω² / 2π` in Hz of the modes with `ω² > 0`, ascending.
    pub fn frequencies_hz(&self) -> Vec<f64> {
        self.omega_sq
            .iter()
            .filter(|&&w2| w2 > 0.0)
            .map(|&w2| w2.sqrt() / std::f64::consts::TAU)
            .collect()
    }

    /// Number of flexible modes.
    pub fn len(&self) -> usize {
        self.omega_sq.len()
    }

    /// Whether there is no flexible mode (never the case for a valid model).
    pub fn is_empty(&self) -> bool {
        self.omega_sq.is_empty()
    }
}

impl FemModel {
    /// Number of flexible modes the model has for `boundary`: `2N + 1` with the motor (free
    /// or locked) and hub both present, `2N` for the rigid joint and the locked hub.
    pub fn flexible_mode_count(&self, boundary: Boundary) -> usize {
        let n = self.dof_count();
        match boundary {
            Boundary::FreeMotor | Boundary::LockedMotor => n + 1,
            Boundary::RigidJoint | Boundary::LockedHub => n,
        }
    }

    /// The mass and stiffness matrices of MODEL.md §4.2 at hub speed `hub_speed_rad_s`,
    /// reduced to `boundary`'s coordinates (see [`SystemMatrices`]).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] named `hub_speed` if the speed is not finite or
    /// `|Ω| > 1e4` rad/s.
    pub fn system(
        &self,
        hub_speed_rad_s: f64,
        boundary: Boundary,
        centrifugal: Centrifugal,
    ) -> Result<SystemMatrices, ModelError> {
        check_hub_speed(hub_speed_rad_s)?;
        let arm = self.arm();
        let (jm, k) = (arm.motor_inertia, arm.joint_stiffness);
        let nb = self.dof_count();
        let a = angle_count(boundary);
        let n = a + nb;
        let kb = self.beam_stiffness(hub_speed_rad_s, centrifugal);
        let mb = self.mass_beam();
        let b = self.coupling();
        let mut mass = Mat::<f64>::zeros(n, n);
        let mut stiffness = Mat::<f64>::zeros(n, n);
        for i in 0..nb {
            for j in 0..nb {
                mass[(a + i, a + j)] = mb[(i, j)];
                stiffness[(a + i, a + j)] = kb[(i, j)];
            }
        }
        // Index of θ, whose row couples to η through b.
        let hub = match boundary {
            Boundary::FreeMotor => Some(1),
            Boundary::LockedMotor | Boundary::RigidJoint => Some(0),
            Boundary::LockedHub => None,
        };
        if let Some(t) = hub {
            for i in 0..nb {
                mass[(t, a + i)] = b[i];
                mass[(a + i, t)] = b[i];
            }
        }
        let j0 = self.hub_side_inertia();
        match boundary {
            Boundary::FreeMotor => {
                mass[(0, 0)] = jm;
                mass[(1, 1)] = j0;
                stiffness[(0, 0)] = k;
                stiffness[(0, 1)] = -k;
                stiffness[(1, 0)] = -k;
                stiffness[(1, 1)] = k;
            }
            Boundary::LockedMotor => {
                mass[(0, 0)] = j0;
                stiffness[(0, 0)] = k;
            }
            Boundary::RigidJoint => mass[(0, 0)] = j0 + jm,
            Boundary::LockedHub => {}
        }
        Ok(SystemMatrices {
            boundary,
            mass,
            stiffness,
        })
    }

    /// All flexible modes at hub speed `hub_speed_rad_s` for `boundary` and `centrifugal`
    /// (MODEL.md §4.2), the rigid-body mode deflated analytically where there is one.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] named `hub_speed` for a non-finite speed or
    /// `|Ω| > 1e4` rad/s ([`MAX_HUB_SPEED_RAD_S`](crate::model::MAX_HUB_SPEED_RAD_S)); the errors of
    /// [`solve_symmetric_definite`] (not expected for a validated arm).
    pub fn modes(
        &self,
        hub_speed_rad_s: f64,
        boundary: Boundary,
        centrifugal: Centrifugal,
    ) -> Result<ModalSolution, ModelError> {
        let sys = self.system(hub_speed_rad_s, boundary, centrifugal)?;
        let rigid = sys.rigid_body_mode();
        let sol =
            solve_symmetric_definite(sys.mass.as_ref(), sys.stiffness.as_ref(), rigid.as_deref())?;
        let full_rows = self.dof_count() + 2;
        let count = sol.omega_sq.len();
        let mut vectors = Mat::<f64>::zeros(full_rows, count);
        let mut x = vec![0.0; sol.vectors.nrows()];
        for c in 0..count {
            for (i, xi) in x.iter_mut().enumerate() {
                *xi = sol.vectors[(i, c)];
            }
            for (i, v) in sys.to_full(&x).into_iter().enumerate() {
                vectors[(i, c)] = v;
            }
        }
        let rigid_body = rigid.map(|_| {
            let norm = (self.hub_side_inertia() + self.arm().motor_inertia).sqrt();
            let mut r = vec![0.0; full_rows];
            r[0] = 1.0 / norm;
            r[1] = 1.0 / norm;
            r
        });
        let stable = sol.omega_sq.iter().all(|&w2| w2 > 0.0);
        Ok(ModalSolution {
            hub_speed_rad_s,
            boundary,
            centrifugal,
            elements: self.elements(),
            stable,
            omega_sq: sol.omega_sq,
            vectors,
            rigid_body,
        })
    }

    /// The lowest `modes` flexible natural frequencies at hub speed `hub_speed_rad_s`.
    ///
    /// When the arm is unstable at that speed (`stable: false`), `frequencies_hz` keeps only
    /// those of the `modes` lowest eigenvalues that are still positive.
    ///
    /// # Errors
    /// As [`FemModel::modes`], and [`ModelError::InvalidParameter`] named `modes` when
    /// `modes` is 0 or exceeds [`FemModel::flexible_mode_count`].
    pub fn spectrum(
        &self,
        hub_speed_rad_s: f64,
        boundary: Boundary,
        centrifugal: Centrifugal,
        modes: usize,
    ) -> Result<Spectrum, ModelError> {
        check_hub_speed(hub_speed_rad_s)?;
        let available = self.flexible_mode_count(boundary);
        if modes == 0 || modes > available {
            return Err(ModelError::InvalidParameter {
                name: "modes",
                range: "1..=2N+1 (free or locked motor), 1..=2N (rigid joint, locked hub), N = model.elements",
                value: modes as f64,
            });
        }
        if let Some(omega_sq) =
            ArrowPencil::new(self, hub_speed_rad_s, boundary, centrifugal).lowest(modes)
        {
            return Ok(Spectrum {
                hub_speed_rad_s,
                boundary,
                centrifugal,
                method: Method::Fem {
                    elements: self.elements(),
                },
                stable: true,
                frequencies_hz: omega_sq
                    .iter()
                    .map(|&w2| w2.sqrt() / std::f64::consts::TAU)
                    .collect(),
            });
        }
        let sol = self.modes(hub_speed_rad_s, boundary, centrifugal)?;
        let frequencies_hz = sol.omega_sq[..modes]
            .iter()
            .filter(|&&w2| w2 > 0.0)
            .map(|&w2| w2.sqrt() / std::f64::consts::TAU)
            .collect();
        Ok(Spectrum {
            hub_speed_rad_s,
            boundary,
            centrifugal,
            method: Method::Fem {
                elements: self.elements(),
            },
            stable: sol.stable,
            frequencies_hz,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ArmParams;

    #[test]
    fn hub_speed_and_mode_count_are_validated() {
        let model = FemModel::new(&ArmParams::default(), 4).unwrap();
        for bad in [f64::NAN, f64::INFINITY, 1.0e4 + 1.0, -2.0e4] {
            let err = model
                .modes(bad, Boundary::FreeMotor, Centrifugal::Stiffening)
                .unwrap_err()
                .to_string();
            assert!(err.contains("hub_speed") && err.contains("10000"), "{err}");
        }
        assert!(
            model
                .modes(-1.0e4, Boundary::LockedHub, Centrifugal::Stiffening)
                .is_ok()
        );
        for b in Boundary::ALL {
            let available = model.flexible_mode_count(b);
            let ok = model.spectrum(0.0, b, Centrifugal::Stiffening, available);
            assert_eq!(ok.unwrap().frequencies_hz.len(), available, "{b}");
            for bad in [0, available + 1] {
                let err = model
                    .spectrum(0.0, b, Centrifugal::Stiffening, bad)
                    .unwrap_err()
                    .to_string();
                assert!(err.contains("`modes`") && err.contains("2N"), "{err}");
            }
        }
        assert_eq!(model.flexible_mode_count(Boundary::FreeMotor), 9);
        assert_eq!(model.flexible_mode_count(Boundary::LockedHub), 8);
    }

    #[test]
    fn boundary_layouts_round_trip() {
        let model = FemModel::new(&ArmParams::default(), 2).unwrap();
        for b in Boundary::ALL {
            let sys = model.system(1.0, b, Centrifugal::Stiffening).unwrap();
            let n = sys.mass.nrows();
            let x: Vec<f64> = (0..n).map(|i| i as f64 + 1.0).collect();
            let q = sys.to_full(&x);
            assert_eq!(q.len(), 6);
            assert_eq!(sys.from_full(&q), x, "{b}");
            match b {
                Boundary::FreeMotor => assert_eq!(n, 6),
                Boundary::LockedMotor => assert_eq!(q[0], 0.0),
                Boundary::RigidJoint => assert_eq!(q[0], q[1]),
                Boundary::LockedHub => assert_eq!((q[0], q[1]), (0.0, 0.0)),
            }
        }
    }
}
