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
}
