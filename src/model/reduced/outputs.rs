//! What the model reports of a state beyond its coordinates: the link shape, the tip
//! kinematics, and projections of a deflection field on the basis.

use super::*;

impl ReducedModel {
    /// Beam shape `w(s)` and slope `w'(s)` at arc length `s ∈ [0, L]` for coordinates `z`.
    pub fn shape_at(&self, z: &[f64], s: f64) -> (f64, f64) {
        let n = self.n;
        let le = self.arm.link_length / self.elements as f64;
        let e = ((s / le).floor() as usize).min(self.elements - 1);
        let xi = ((s - e as f64 * le) / le).clamp(0.0, 1.0);
        let sv = HermiteElement::new(le).shape(xi);
        let (mut w, mut ws) = (0.0, 0.0);
        for (a, dof) in element_dofs(e).into_iter().enumerate() {
            if let Some(gd) = dof {
                let mut eta = 0.0;
                for i in 0..n {
                    eta += self.basis[gd * n + i] * z[i];
                }
                w += sv.n[a] * eta;
                ws += sv.d1[a] * eta;
            }
        }
        (w, ws)
    }

    /// Curvature `w''(s)` at arc length `s ∈ [0, L]` for coordinates `z`.
    pub(crate) fn curvature_at(&self, z: &[f64], s: f64) -> f64 {
        let n = self.n;
        let le = self.arm.link_length / self.elements as f64;
        let e = ((s / le).floor() as usize).min(self.elements - 1);
        let xi = ((s - e as f64 * le) / le).clamp(0.0, 1.0);
        let sv = HermiteElement::new(le).shape(xi);
        let mut curvature = 0.0;
        for (a, dof) in element_dofs(e).into_iter().enumerate() {
            if let Some(gd) = dof {
                let eta: f64 = (0..n).map(|i| self.basis[gd * n + i] * z[i]).sum();
                curvature += sv.d2[a] * eta;
            }
        }
        curvature
    }

    /// Tip kinematics for state `q` and rates `q̇`.
    pub fn tip(&self, q: &[f64], qdot: &[f64]) -> TipState {
        let n = self.n;
        let z = &q[2..];
        let zd = &qdot[2..];
        let (mut w, mut wd, mut ws, mut u) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            w += self.tip_w[i] * z[i];
            wd += self.tip_w[i] * zd[i];
            ws += self.tip_slope[i] * z[i];
            let mut az = 0.0;
            for j in 0..n {
                az += self.tip_a[i * n + j] * z[j];
            }
            u += 0.5 * az * z[i];
        }
        let x_hub = self.arm.hub_radius + self.arm.link_length - u;
        let (sn, cs) = q[1].sin_cos();
        TipState {
            deflection: w,
            deflection_rate: wd,
            slope: ws,
            foreshortening: u,
            position: [cs * x_hub - sn * w, sn * x_hub + cs * w],
        }
    }

    /// Projects the beam field `f(s)` (sampled through `field`) onto this basis in the
    /// link-mass-weighted least-squares sense: `z = (∫ρψψᵀ)⁻¹ ∫ρ ψ f ds`.
    pub(crate) fn project_field(&self, field: impl Fn(f64) -> f64, out: &mut [f64]) {
        let n = self.n;
        let le = self.arm.link_length / self.elements as f64;
        let element = HermiteElement::new(le);
        let rho = self.arm.mass_per_length;
        out.iter_mut().for_each(|o| *o = 0.0);
        for e in 0..self.elements {
            for gp in 0..6 {
                let xi = 0.5 * (1.0 + GAUSS6_X[gp]);
                let wt = 0.5 * le * GAUSS6_W[gp] * rho;
                let s = (e as f64 + xi) * le;
                let f = field(s);
                let nf = element.shape(xi).n;
                for (a, dof) in element_dofs(e).into_iter().enumerate() {
                    if let Some(gd) = dof {
                        for i in 0..n {
                            out[i] += wt * f * nf[a] * self.basis[gd * n + i];
                        }
                    }
                }
            }
        }
        cholesky_solve(&self.link_mass_chol, n, out);
    }

    /// Beam-field value `w(s)` at `s` for coordinates `z` (deflection only).
    pub(crate) fn field_at(&self, z: &[f64], s: f64) -> f64 {
        self.shape_at(z, s).0
    }

    /// Root bending moment `M0 = EI ψ''(0)ᵀ z` in N·m for modal coordinates `z`.
    pub fn root_moment(&self, z: &[f64]) -> f64 {
        self.arm.flexural_rigidity * self.curvature_at(z, 0.0)
    }

    /// Specific force at the tip in the state `(q, q̇)` with accelerations `q̈` (from
    /// [`ReducedModel::accelerations`]), in m/s², in the frame turned by `θ + w'(L)`: `[0]`
    /// along the deformed link's tangent, `[1]` normal to it (MODEL.md §7).
    ///
    /// With `p = (x, y) = (R + L − u(L), w(L))` in the hub frame the tip's inertial
    /// acceleration in hub-frame components is
    /// `(ẍ − 2θ̇ẏ − θ̈y − θ̇²x, ÿ + 2θ̇ẋ + θ̈x − θ̇²y)`, then turned by `−w'(L)` into the tip
    /// frame (MODEL.md §7).
    pub fn tip_specific_force(&self, q: &[f64], qdot: &[f64], qddot: &[f64]) -> [f64; 2] {
        let n = self.n;
        let (z, zd, zdd) = (&q[2..2 + n], &qdot[2..2 + n], &qddot[2..2 + n]);
        // u(L) = ½ zᵀA z, u̇ = zᵀA ż, ü = żᵀA ż + zᵀA z̈ (A = A(L) symmetric), row by row
        // (no allocation: the sensors are read on the real-time loop).
        let (mut u, mut u_dot, mut u_ddot) = (0.0, 0.0, 0.0);
        for (i, row) in self.tip_a.chunks_exact(n).enumerate() {
            let (az, azd) = (dot(row, z), dot(row, zd));
            u += 0.5 * z[i] * az;
            u_dot += az * zd[i];
            u_ddot += zd[i] * azd + az * zdd[i];
        }
        let arm = &self.arm;
        let x = arm.hub_radius + arm.link_length - u;
        let (xd, xdd) = (-u_dot, -u_ddot);
        let (y, yd, ydd) = (
            dot(&self.tip_w, z),
            dot(&self.tip_w, zd),
            dot(&self.tip_w, zdd),
        );
        let (w, wdd) = (qdot[1], qddot[1]);
        let ax = xdd - 2.0 * w * yd - wdd * y - w * w * x;
        let ay = ydd + 2.0 * w * xd + wdd * x - w * w * y;
        let (sn, cs) = dot(&self.tip_slope, z).sin_cos();
        [cs * ax + sn * ay, -sn * ax + cs * ay]
    }
}
