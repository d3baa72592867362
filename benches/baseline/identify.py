"""The identification benchmark's problem (``benches/identify.rs``) as a Python user would solve
it: the twin's reduced model (MODEL.md §5) rebuilt in numpy for every trial parameter set,
integrated by fixed-step RK4, and fitted by ``scipy.optimize.least_squares``.

Same problem as the crate's fit (MODEL.md §7, ``src/identify/fit.rs``): the record the bench
wrote (5 s at 200 Hz, motor and hub angles with 2e-4 rad of noise, pulse torque held from
sample to sample), the same start values, the parameters ``log k``, ``log EI``, ``log mp`` and
the initial angle, residuals ``(ŷ − y)/σ``; the same staged horizon (three periods of the
start model's lowest flexible mode after the torque first moves, growing by 1.6 to the whole
record) and the same noise weights (each output's RMS residual of the previous stage, the final
stage repeated until they change by less than 2 %, at most 4 times). What differs is what a
user would write: numpy tensors and RK4 instead of the crate's Gauss–Legendre integrator, and
MINPACK's Levenberg–Marquardt with forward-difference Jacobians.

The reduced model: the rigid-body mode plus the ``modes`` lowest flexible modes of the speed-0
free-motor FEM (``fem.assemble`` at Ω = 0, ``scipy.linalg.eigh``), their beam parts scaled to
unit link mass, and the tensors ``Mw``, ``G``, ``c``, ``S``, ``Q4``, ``Kz`` by 6-point Gauss
quadrature per element (``A(s)`` inside an element by 3-point Gauss), as
``ReducedModel::new`` builds them; ``reduced.Model`` integrates them.

Usage: identify.py PROBLEM.json OUT.json [--repeat N] [--criterion ESTIMATES.json]
Prints the comparison and exits 1 when the numpy model's tensors differ from the crate's by more
than ``PORT_TOL`` or a fitted parameter differs from the crate's by more than ``AGREE_SE`` of its
standard error.
"""

import argparse
import json
import math
import time

import numpy as np
import scipy.linalg
import scipy.optimize

import fem
import reduced

AGREE_SE = 0.1           # allowed |ours − baseline| per parameter, in ours' standard errors
PORT_TOL = 1e-8          # numpy tensors vs the crate's (rel. to the largest entry): two eigensolvers
                         # agree on the basis vectors to ~1e-9
HORIZON_GROWTH = 1.6
FIRST_PERIODS = 3.0
REWEIGHTS = 4
REWEIGHT_TOL = 0.02
# RK4 sub-steps: hω on the highest retained mode at most this. At 0.07 (4 sub-steps per 1 ms at
# 40 elements) the angles at the crate's optimum are within 1.5e-8 rad RMS of 16 sub-steps; at
# 0.25 (2 sub-steps) they were 3.8e-6 rad off 8 sub-steps, a bias that moved the estimates by
# 0.2 standard errors (the noise is 2e-4 rad on 2002 values).
MAX_H_OMEGA_RK4 = 0.07

_G6_X, _G6_W = np.polynomial.legendre.leggauss(6)
_G3_X, _G3_W = np.polynomial.legendre.leggauss(3)


def _hermite(xi, le):
    """Values, first and second s-derivatives of the Hermite cubics at ξ ∈ [0, 1]."""
    n, d = fem._hermite(xi, le)
    dd = np.array([(12 * xi - 6) / le**2, (6 * xi - 4) / le, (6 - 12 * xi) / le**2, (6 * xi - 2) / le])
    return n, d, dd


def build(arm, modes, elements, step_s):
    """The reduced model's tensors (the ``reduced.Model`` dict) and its retained frequencies."""
    L, EI, rho = arm["link_length"], arm["flexural_rigidity"], arm["mass_per_length"]
    R, mp, Jp = arm["hub_radius"], arm["payload_mass"], arm["payload_inertia"]
    M, K = fem.assemble(arm, elements, 0.0)
    w2, vec = scipy.linalg.eigh(K, M)
    nb = 2 * elements
    Mb = M[2:, 2:]
    basis = np.empty((nb, modes))
    for i in range(modes):
        col = vec[2:, 1 + i]          # flexible modes; column 0 is the rigid-body mode
        scale = (1.0 if col[nb - 2] >= 0 else -1.0) / math.sqrt(col @ Mb @ col)
        basis[:, i] = scale * col
    retained = np.sqrt(np.maximum(w2[1 : 1 + modes], 0.0)) / (2 * math.pi)
    n = modes
    le = L / elements
    mrho = np.zeros((n, n)); kz = np.zeros((n, n)); g = np.zeros((n, n)); c = np.zeros(n)
    c3 = np.zeros((n, n, n)); q4 = np.zeros((n, n, n, n)); a_node = np.zeros((n, n))

    def inner(eb, x1):
        """∫ ψ'ψ'ᵀ over [0, x1] of the element (3-point Gauss)."""
        acc = np.zeros((n, n))
        half = 0.5 * x1
        for x, w in zip(_G3_X, _G3_W):
            _, d, _ = _hermite(half * (1 + x), le)
            v = d @ eb
            acc += half * le * w * np.outer(v, v)
        return acc

    for e in range(elements):
        eb = np.zeros((4, n))
        for a in range(4):
            gd = (2 * (e - 1) + a if e > 0 else None) if a < 2 else 2 * e + a - 2
            if gd is not None:
                eb[a] = basis[gd]
        for x, w in zip(_G6_X, _G6_W):
            xi = 0.5 * (1 + x)
            wt = 0.5 * le * w
            s = (e + xi) * le
            nf, d, dd = _hermite(xi, le)
            phi, ddphi = nf @ eb, dd @ eb
            a = a_node + inner(eb, xi)
            wr = wt * rho
            c += wr * (R + s) * phi
            mrho += wr * np.outer(phi, phi)
            kz += wt * EI * np.outer(ddphi, ddphi)
            g += wr * (R + s) * a
            c3 += wr * np.einsum("ij,k->ijk", a, phi)
            q4 += wr * np.einsum("ij,kl->ijkl", a, a)
        a_node = a_node + inner(eb, 1.0)
    nf, d, _ = _hermite(1.0, le)
    tip_w, tip_slope = nf @ eb, d @ eb
    c += mp * (R + L) * tip_w + Jp * tip_slope
    mw = mrho + mp * np.outer(tip_w, tip_w)
    g += mp * (R + L) * a_node
    c3 += mp * np.einsum("ij,k->ijk", a_node, tip_w)
    q4 += mp * np.einsum("ij,kl->ijkl", a_node, a_node)
    s3 = 0.5 * (c3 + c3.transpose(0, 2, 1)) - 0.5 * c3.transpose(2, 0, 1)
    j0 = arm["hub_inertia"] + rho * ((R + L) ** 3 - R**3) / 3 + mp * (R + L) ** 2 + Jp
    substeps = max(1, math.ceil(step_s * 2 * math.pi * retained.max() / MAX_H_OMEGA_RK4))
    red = {
        "modes": n, "motor_inertia": arm["motor_inertia"], "joint_stiffness": arm["joint_stiffness"],
        "j0": j0, "c": c, "mw_minus_g": mw - g, "mj": mw + Jp * np.outer(tip_slope, tip_slope),
        "kz": kz, "s3": s3, "q4": q4, "step_s": step_s, "substeps": substeps,
    }
    return red, retained


class Problem:
    """The record, the fixed settings and the staged weighted residuals."""

    NAMES = ("joint_stiffness", "flexural_rigidity", "payload_mass")

    def __init__(self, prob):
        self.arm = dict(prob["arm"])
        self.modes, self.elements = prob["modes"], prob["elements"]
        self.h = 1.0 / prob["physics_rate_hz"]
        rec = prob["record"]
        self.t = np.array(rec["t_s"])
        self.tau = np.array(rec["torque_Nm"])
        self.y = np.array([rec["motor_angle_rad"], rec["hub_angle_rad"]])
        self.per = int(round((self.t[1] - self.t[0]) / self.h))
        assert np.allclose(np.diff(self.t), self.per * self.h), "uniform record on the physics grid"
        self.simulations = 0

    def arm_at(self, x):
        arm = dict(self.arm)
        for name, v in zip(self.NAMES, x[:3]):
            arm[name] = math.exp(v)
        return arm

    def predict(self, x, samples):
        """Motor and hub angle at the first ``samples`` record times, from rest at angle x[3]."""
        self.simulations += 1
        red, _ = build(self.arm_at(x), self.modes, self.elements, self.h)
        model = reduced.Model(red)
        d = model.n + 2
        y = np.zeros(2 * d)
        hs = model.h / model.substeps
        f = model.rhs
        out = np.empty((2, samples))
        out[:, 0] = y[:2]
        for k in range(1, samples):
            tau = float(self.tau[k - 1])     # held from sample k − 1 to sample k
            for _ in range(self.per * model.substeps):
                k1 = f(y, tau)
                k2 = f(y + 0.5 * hs * k1, tau)
                k3 = f(y + 0.5 * hs * k2, tau)
                k4 = f(y + hs * k3, tau)
                y = y + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            out[:, k] = y[:2]
        return out + x[3]

    def residuals(self, x, samples, sigma):
        return ((self.predict(x, samples) - self.y[:, :samples]) / sigma[:, None]).ravel()

    def horizons(self, f1):
        t0, total = self.t[0], self.t[-1] - self.t[0]
        first = next((t for t, v in zip(self.t, self.tau) if v != 0.0), t0) - t0
        out, h = [], first + FIRST_PERIODS / max(f1, 1e-3)
        while h < total:
            out.append(h)
            h = first + (h - first) * HORIZON_GROWTH
        return out + [total]


def fit(prob, start):
    """The staged fit from ``start`` (arm dict); returns (x, covariance, horizons, sigma, nfev)."""
    p = Problem(prob)
    x = np.array([math.log(start[n]) for n in Problem.NAMES] + [0.0])
    _, retained = build(start, p.modes, p.elements, p.h)
    horizons = p.horizons(retained[0])
    samples_of = lambda hz: int(np.searchsorted(p.t, p.t[0] + hz + 1e-9 * p.h, side="right"))

    def rms(x, samples):
        r = p.predict(x, samples) - p.y[:, :samples]
        return np.maximum(np.sqrt(np.mean(r * r, axis=1)), 1e-15)

    sigma = rms(x, samples_of(horizons[0]))
    for stage, hz in enumerate(horizons):
        samples = samples_of(hz)
        for _ in range(REWEIGHTS if stage == len(horizons) - 1 else 1):
            sol = scipy.optimize.least_squares(p.residuals, x, method="lm", args=(samples, sigma))
            x = sol.x
            new = rms(x, samples)
            change = float(np.max(np.abs(new / sigma - 1)))
            sigma = new
            if change < REWEIGHT_TOL:
                break
    r = p.residuals(x, samples, sigma)
    jac = sol.jac
    s2 = r @ r / (len(r) - len(x))
    cov = s2 * np.linalg.inv(jac.T @ jac)
    return x, cov, horizons, sigma, p.simulations


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("out")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--criterion", help="criterion's estimates.json of the crate's fit")
    args = ap.parse_args()
    with open(args.problem) as f:
        prob = json.load(f)
    start = dict(prob["arm"])
    # The port first: the start model's tensors against the crate's.
    red, retained = build(start, prob["modes"], prob["elements"], 1.0 / prob["physics_rate_hz"])
    ref = prob["start_model"]
    port = max(
        float(np.max(np.abs(np.ravel(red[k]) - np.array(ref[k])) / np.max(np.abs(ref[k]))))
        for k in ("c", "mw_minus_g", "mj", "kz", "s3", "q4")
    )
    port = max(port, abs(red["j0"] / ref["j0"] - 1),
               float(np.max(np.abs(retained / np.array(ref["retained_hz"]) - 1))))
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        x, cov, horizons, sigma, sims = fit(prob, start)
        times.append(time.perf_counter() - t0)
        print(f"baseline fit {len(times)}: {times[-1]:.1f} s", flush=True)
    values = np.exp(x[:3])
    se = values * np.sqrt(np.diag(cov)[:3])
    ours = prob["ours"]
    stages = len(horizons) == len(ours["horizons"]) and np.allclose(horizons, ours["horizons"], rtol=0, atol=1e-6)
    rows, ok = [], port < PORT_TOL and stages
    for i, name in enumerate(Problem.NAMES):
        o = ours["parameters"][i]
        off = abs(values[i] - o["value"]) / o["std_error"]
        ok &= off <= AGREE_SE
        rows.append({"name": o["name"], "ours": o["value"], "ours_se": o["std_error"],
                     "baseline": float(values[i]), "baseline_se": float(se[i]),
                     "difference_in_se": float(off)})
    ours_s = None
    if args.criterion:
        with open(args.criterion) as f:
            ours_s = json.load(f)["median"]["point_estimate"] * 1e-9
    result = {
        "baseline_median_s": float(np.median(times)), "baseline_times_s": times,
        "ours_median_s": ours_s, "simulations": sims, "horizons": horizons,
        "ours_horizons": ours["horizons"], "sigma": sigma.tolist(), "parameters": rows,
        "agree_se": AGREE_SE, "agree": bool(ok), "tensor_rel_diff": port,
        "rk4_substeps": red["substeps"],
    }
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    for r in rows:
        print(f"{r['name']:24} ours {r['ours']:.6f} ± {r['ours_se']:.2e}  baseline {r['baseline']:.6f} "
              f"± {r['baseline_se']:.2e}  |Δ| = {r['difference_in_se']:.3f} SE (allowed {AGREE_SE})")
    print(f"numpy model vs the crate's: tensors and frequencies within {port:.1e} (allowed {PORT_TOL:g}); "
          f"RK4 with {red['substeps']} sub-steps per {1e3 / prob['physics_rate_hz']:g} ms step")
    print(f"stages: {len(horizons)} horizons, {'the same as' if stages else 'NOT the same as'} the crate's "
          f"({', '.join(f'{h:.3f}' for h in horizons)} s)")
    print(f"baseline: median {result['baseline_median_s']:.2f} s over {len(times)} fits "
          f"({sims} simulations per fit)")
    if ours_s:
        print(f"ours: criterion median {ours_s:.3f} s; baseline / ours = {result['baseline_median_s'] / ours_s:.0f}x")
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    main()
