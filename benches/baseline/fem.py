"""The MODEL.md §4.2 natural-frequency problem as a controls engineer would write it in Python:
element-by-element assembly of the Hermite-cubic Euler-Bernoulli FEM in numpy, then
``scipy.linalg.eigh(K, M)``.

Same problem as the crate's ``benches/frequencies.rs``: the default arm, free motor,
``q = [θm, θ, η]``, hub speed Ω = 20 rad/s, centrifugal stiffening with softening
(``K_ηη = Kb + Ω² (G − Mw)``), the five lowest flexible frequencies, 10/20/40/80 elements.

``compare(model, repeat_s)`` checks the assembled matrices and the frequencies against the
ones the crate exported (``examples/export_model.rs``) and times, side by side, the whole
solve (assembly + eigh) and ``eigh`` alone.
"""

import math
import time

import numpy as np
import scipy.linalg

# 4-point Gauss-Legendre on [-1, 1]: exact for the degree-4 (mass, P̂ with slopes) integrands.
_G4_X, _G4_W = np.polynomial.legendre.leggauss(4)


def _hermite(xi, le):
    """Hermite-cubic shape functions at ξ ∈ [0, 1] of an element of length ``le``:
    values and first derivatives w.r.t. s for the local DOFs (w1, w1', w2, w2')."""
    x2, x3 = xi * xi, xi * xi * xi
    n = np.array([1 - 3 * x2 + 2 * x3, le * (xi - 2 * x2 + x3), 3 * x2 - 2 * x3, le * (x3 - x2)])
    d = np.array([(6 * x2 - 6 * xi) / le, 1 - 4 * xi + 3 * x2, (6 * xi - 6 * x2) / le, 3 * x2 - 2 * xi])
    return n, d


def assemble(arm, elements, omega):
    """(M, K) of MODEL.md §4.2, free motor, softening, at hub speed ``omega`` (rad/s)."""
    L, EI, rho = arm["link_length"], arm["flexural_rigidity"], arm["mass_per_length"]
    R, Jh, Jm = arm["hub_radius"], arm["hub_inertia"], arm["motor_inertia"]
    k, mp, Jp = arm["joint_stiffness"], arm["payload_mass"], arm["payload_inertia"]
    le = L / elements
    nb = 2 * elements
    Mb = np.zeros((nb, nb))
    Kb = np.zeros((nb, nb))
    G = np.zeros((nb, nb))
    b = np.zeros(nb)
    # Closed-form element matrices (Przemieniecki, Theory of Matrix Structural Analysis, 1968).
    ke = EI / le**3 * np.array([
        [12, 6 * le, -12, 6 * le],
        [6 * le, 4 * le**2, -6 * le, 2 * le**2],
        [-12, -6 * le, 12, -6 * le],
        [6 * le, 2 * le**2, -6 * le, 4 * le**2],
    ])
    me = rho * le / 420 * np.array([
        [156, 22 * le, 54, -13 * le],
        [22 * le, 4 * le**2, 13 * le, -3 * le**2],
        [54, 13 * le, 156, -22 * le],
        [-13 * le, -3 * le**2, -22 * le, 4 * le**2],
    ])
    for e in range(elements):
        dofs = [2 * e - 2, 2 * e - 1, 2 * e, 2 * e + 1]  # root node (e = 0) clamped
        ge = np.zeros((4, 4))
        be = np.zeros(4)
        for x, w in zip(_G4_X, _G4_W):
            xi = 0.5 * (1 + x)
            s = (e + xi) * le
            n, d = _hermite(xi, le)
            p_hat = rho * (R * (L - s) + (L * L - s * s) / 2) + mp * (R + L)
            ge += 0.5 * le * w * p_hat * np.outer(d, d)
            be += 0.5 * le * w * rho * (R + s) * n
        for a in range(4):
            if dofs[a] < 0:
                continue
            b[dofs[a]] += be[a]
            for c in range(4):
                if dofs[c] < 0:
                    continue
                Mb[dofs[a], dofs[c]] += me[a, c]
                Kb[dofs[a], dofs[c]] += ke[a, c]
                G[dofs[a], dofs[c]] += ge[a, c]
    tip_w, tip_s = nb - 2, nb - 1
    Mw = Mb.copy()
    Mw[tip_w, tip_w] += mp
    Mb = Mw.copy()
    Mb[tip_s, tip_s] += Jp
    b[tip_w] += mp * (R + L)
    b[tip_s] += Jp
    J0 = Jh + rho * ((R + L) ** 3 - R**3) / 3 + mp * (R + L) ** 2 + Jp
    n = nb + 2
    M = np.zeros((n, n))
    K = np.zeros((n, n))
    M[0, 0] = Jm
    M[1, 1] = J0
    M[1, 2:] = b
    M[2:, 1] = b
    M[2:, 2:] = Mb
    K[:2, :2] = [[k, -k], [-k, k]]
    K[2:, 2:] = Kb + omega**2 * (G - Mw)
    return M, K


def frequencies(M, K, count):
    """The ``count`` lowest flexible frequencies (Hz): eigh, rigid-body mode (ω = 0) dropped."""
    w2 = scipy.linalg.eigh(K, M, eigvals_only=True)
    return np.sqrt(w2[1 : 1 + count]) / (2 * math.pi)


def solve(arm, elements, omega, count):
    """What a user calls: assemble, then solve."""
    M, K = assemble(arm, elements, omega)
    return frequencies(M, K, count)


def _median_time(fn, repeat_s):
    """Median wall time (s) of ``fn()`` over as many calls as fit in ``repeat_s`` (≥ 7)."""
    fn()
    times = []
    t_end = time.perf_counter() + repeat_s
    while len(times) < 7 or time.perf_counter() < t_end:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), len(times)


def compare(model, repeat_s):
    """Per mesh: matrix and frequency agreement with the crate, and median times (s)."""
    arm = model["arm"]
    rows = []
    for case in model["fem"]:
        n, omega = case["elements"], case["hub_speed_rad_s"]
        ours_f = np.array(case["frequencies_hz"])
        M, K = assemble(arm, n, omega)
        Mr, Kr = np.array(case["mass"]), np.array(case["stiffness"])
        f = frequencies(M, K, len(ours_f))
        w2 = scipy.linalg.eigh(K, M, eigvals_only=True)
        # Round-off floor of the lowest flexible frequency: |δω²| ≈ ε ω²_max, so
        # |δf/f| ≈ ½ ε ω²_max / ω²_1; the agreement asked is 1e-9 or 100× that floor.
        tol = max(1e-9, 100 * 0.5 * np.finfo(float).eps * w2[-1] / w2[1])
        t_full, calls = _median_time(lambda: solve(arm, n, omega, len(ours_f)), repeat_s)
        t_eigh, _ = _median_time(lambda: scipy.linalg.eigh(K, M, eigvals_only=True), repeat_s)
        t_eigh_vec, _ = _median_time(lambda: scipy.linalg.eigh(K, M), repeat_s)
        rows.append({
            "elements": n,
            "mass_rel_diff": float(np.abs(M - Mr).max() / np.abs(Mr).max()),
            "stiffness_rel_diff": float(np.abs(K - Kr).max() / np.abs(Kr).max()),
            "freq_rel_diff": float(np.max(np.abs(f / ours_f - 1))),
            "freq_tol": float(tol),
            "frequencies_hz": f.tolist(),
            "ours_frequencies_hz": ours_f.tolist(),
            "python_full_s": t_full,
            "eigh_s": t_eigh,
            "eigh_vectors_s": t_eigh_vec,
            "calls": calls,
        })
    return rows
