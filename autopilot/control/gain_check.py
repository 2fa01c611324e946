"""Does a gain set meet the paper's sufficient stability conditions?

Paper section 3, eqs (21)-(26), gains per unit inertia / per unit mass:

- (22) ``W1 = [[k_Omega - 1, -1/2], [-1/2, k_R]]`` positive definite
  (the attitude loop; also section 3.1).
- (23) ``W2 = [[c1 k_x - m k_i, (c2 + m k_x)/2], [(c2 + m k_x)/2, m k_v - c1]]``,
  (25) ``M1 = [[c1 k_i / 2, m k_i / 2], [m k_i / 2, c2]]`` and
  (26) ``M2 = [[m k_x + c1 k_v + c2, c1/2], [c1/2, m/2]]`` positive definite
  for some ``c1, c2 > 0`` (the Lyapunov function ``V4`` is positive and
  decreasing); found here by a numerical search.
- (21) ``min eig W2 > 4 ||W_T||^2 / min eig W1`` with ``W_T`` (24), which
  depends on the flight envelope (``B_max``, ``chi_max``, ``alpha_0``), so it
  is checked only when an :class:`Envelope` is given.

Correction: the paper prints ``W2[0][0] = m k_i - c1 k_x``. Differentiating
``V4`` along ``e_v_dot = -k_x e_x - k_v e_v - k_i chi`` gives the
``|e_x|^2`` coefficient ``-(c1 k_x - m k_i)``, so ``W2[0][0] = c1 k_x - m k_i``.
With the printed sign, W2 > 0 needs ``c2 < 2 m sqrt(k_i k_v) - m k_x``
while M1 > 0 needs ``c2 > 0``: no gain set with ``k_x^2 >= 4 k_i k_v``
(Table 2 among them) could ever pass. docs/gain-check.md has the derivation.

Condition (21) is a time-scale separation demand (the attitude loop much
faster than the position loop). With Table 2's gains it does not hold for
any envelope with ``B_max >= g/2`` (``||W_T|| >= m B_max``); the paper's
gains are stable in simulation nonetheless (the conditions are sufficient,
not necessary). We report it, and gate on it only when asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Envelope:
    """Bounds of condition (17)-(20): ``||v_d_dot - g e3|| < B_max``,
    ``||chi|| < chi_max``, maximum eigen-angle ``alpha_0`` of the attitude error."""

    B_max: float
    chi_max: float
    alpha_0: float = 0.0


@dataclass
class GainCheckResult:
    ok: bool
    reasons: list[str] = field(default_factory=list)
    c1: float | None = None
    c2: float | None = None
    margin: float = -math.inf  # min eigenvalue over W2, M1, M2 at (c1, c2)
    w1_min_eig: float = -math.inf
    time_scale_ratio: float | None = None  # min eig W2 / (4 ||W_T||^2 / min eig W1); > 1 meets (21)

    def __bool__(self) -> bool:
        return self.ok

    @property
    def reason(self) -> str:
        return "; ".join(self.reasons) if self.reasons else "meets the conditions"


def _min_eig_2x2(a, b, d):
    """Smallest eigenvalue of [[a, b], [b, d]] (works on arrays)."""
    return 0.5 * (a + d) - np.sqrt((0.5 * (a - d)) ** 2 + b * b)


def w1_matrix(k_R: float, k_Omega: float) -> np.ndarray:
    """eq (22)."""
    return np.array([[k_Omega - 1.0, -0.5], [-0.5, k_R]])


def w2_matrix(m, k_x, k_v, k_i, c1, c2) -> np.ndarray:
    """eq (23), with the (1,1) sign corrected (module docstring)."""
    off = 0.5 * (c2 + m * k_x)
    return np.array([[c1 * k_x - m * k_i, off], [off, m * k_v - c1]])


def wt_matrix(m, k_v, k_i, c1, env: Envelope) -> np.ndarray:
    """eq (24)."""
    s = 1.0 / (1.0 - env.alpha_0)
    return s * np.array(
        [[0.0, c1 * k_i * env.chi_max + c1 * env.B_max], [0.0, m * env.B_max + c1 * k_v + m * k_i * env.chi_max]]
    )


def _position_margin(m, k_x, k_v, k_i, c1, c2):
    """Smallest eigenvalue over W2 (23), M1 (25) and M2 (26); arrays allowed."""
    off = 0.5 * (c2 + m * k_x)
    w2 = _min_eig_2x2(c1 * k_x - m * k_i, off, m * k_v - c1)
    m2 = _min_eig_2x2(m * k_x + c1 * k_v + c2, 0.5 * c1, 0.5 * m)
    if k_i > 0.0:
        m1 = _min_eig_2x2(0.5 * c1 * k_i, 0.5 * m * k_i, c2)
        return np.minimum(np.minimum(w2, m1), m2)
    # no integrator state: the chi terms of V4 (and M1) vanish
    return np.minimum(w2, m2)


def check_gains(
    k_x: float,
    k_v: float,
    k_i: float,
    k_R: float,
    k_Omega: float,
    mass: float,
    envelope: Envelope | None = None,
    refine: bool = True,
) -> GainCheckResult:
    """Say whether the gains meet the paper's sufficient conditions, and why not.

    ``refine=False`` (for callers that need only the verdict: a parameter's validation, the
    campaign report's gain plane): without an envelope, a grid point that already makes the
    margin positive is the certificate and the Nelder-Mead refinement is skipped (it only looks
    for one when the grid has none). Same ``ok`` and reasons; ``margin``, ``c1``, ``c2`` are
    then the grid's (a margin no larger than the refined one)."""
    res = GainCheckResult(ok=False)
    named = {"k_x": k_x, "k_v": k_v, "k_i": k_i, "k_R": k_R, "k_Omega": k_Omega, "mass": mass}
    for name, v in named.items():
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            res.reasons.append(f"{name} = {v!r} is not a finite number")
        elif v < 0.0 or (v == 0.0 and name != "k_i"):
            res.reasons.append(f"{name} = {v} must be {'>= 0' if name == 'k_i' else '> 0'}")
    if res.reasons:
        return res
    m = float(mass)
    W1 = w1_matrix(k_R, k_Omega)
    res.w1_min_eig = float(np.linalg.eigvalsh(W1)[0])
    if res.w1_min_eig <= 0.0:
        why = "k_Omega - 1 <= 0" if k_Omega <= 1.0 else "(k_Omega - 1) k_R <= 1/4"
        res.reasons.append(f"W1 (eq 22) is not positive definite ({why}; min eigenvalue {res.w1_min_eig:.4g})")
    # (c1, c2) search: coarse log grid, then Nelder-Mead on the best cell
    c1_hi = m * k_v
    c1 = np.geomspace(1e-4 * c1_hi, c1_hi, 120)[:, None]
    c2 = np.geomspace(1e-4, 1e4, 160)[None, :]
    grid = _position_margin(m, k_x, k_v, k_i, c1, c2)
    i, j = np.unravel_index(np.argmax(grid), grid.shape)
    x0 = np.log([c1[i, 0], c2[0, j]])
    best = (float(grid[i, j]), tuple(np.exp(x0)))
    if refine or envelope is not None or best[0] <= 0.0:
        from scipy.optimize import minimize  # here: importing scipy costs 0.4 s at every command's start

        opt = minimize(
            lambda z: -float(_position_margin(m, k_x, k_v, k_i, math.exp(z[0]), math.exp(z[1]))),
            x0,
            method="Nelder-Mead",
            options={"xatol": 1e-8, "fatol": 1e-12, "maxiter": 400},
        )
        best = max(best, (-float(opt.fun), tuple(np.exp(opt.x))))
    res.margin, (res.c1, res.c2) = best[0], (float(best[1][0]), float(best[1][1]))
    if res.margin <= 0.0:
        res.reasons.append(
            "no (c1, c2) > 0 makes W2 (eq 23), M1 (eq 25) and M2 (eq 26) positive definite "
            f"(best min eigenvalue {res.margin:.4g} at c1={res.c1:.4g}, c2={res.c2:.4g})"
        )
    if envelope is not None and res.margin > 0.0 and res.w1_min_eig > 0.0:
        W2 = w2_matrix(m, k_x, k_v, k_i, res.c1, res.c2)
        WT = wt_matrix(m, k_v, k_i, res.c1, envelope)
        need = 4.0 * np.linalg.norm(WT, 2) ** 2 / res.w1_min_eig
        res.time_scale_ratio = float(np.linalg.eigvalsh(W2)[0] / need)
        if res.time_scale_ratio <= 1.0:
            res.reasons.append(
                f"condition (21) fails: min eig W2 = {np.linalg.eigvalsh(W2)[0]:.4g} <= "
                f"4 ||W_T||^2 / min eig W1 = {need:.4g} for {envelope}"
            )
    res.ok = not res.reasons
    return res
