"""Preconditioned conjugate gradients for the symmetric positive definite pressure
systems of the schemes (kernels.ppe: ppe_coefficients, ppe_matvec), matrix-free over the
Domain interface.

Every iteration refreshes the halo copies of the search direction before the product, so a
row sees its neighbours' values as on one rank, and its dot products are exact sums
(parsph.exactsum): the iterates, the iteration count and the answer are the same bits on
any rank count. Preconditioner: the diagonal (Jacobi). Stop: relative residual
||b - (A + d) x|| <= tol ||b|| over the owned unknowns, or max_iter iterations.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels.ppe import ppe_matvec


@dataclass
class SolveReport:
    iterations: int
    residual: float      # ||r|| / ||b|| at the end (0 for b = 0)
    converged: bool


def conjugate_gradients(domain, owned, nb_start, nb_index, coef, diag, d, unknown, b, x,
                        tol, max_iter) -> SolveReport:
    """Solve (A + d) x = b for the unknown particles, starting from x (the warm start;
    overwritten with the solution, halo rows refreshed, 0 on every other particle).
    `owned`: the Domain's owned-row index; b: 0 outside the unknowns."""
    n = len(x)
    x[~unknown] = 0.0
    work = np.zeros(n)

    def product(v, out):
        domain.refresh_arrays(v)
        ppe_matvec(nb_start, nb_index, coef, diag, d, unknown, v, out)

    def dots(*pairs):
        return domain.exact_sums([u[owned] * v[owned] for u, v in pairs])

    (bb,) = dots((b, b))
    if bb == 0.0:                    # no source: the solution is 0, exactly
        x[:] = 0.0
        return SolveReport(0, 0.0, True)
    product(x, work)
    r = np.where(unknown, b - work, 0.0)
    diag_d = diag + d
    minv = np.divide(1.0, diag_d, out=np.zeros(n), where=unknown & (diag_d > 0.0))
    z = minv * r
    direction = z.copy()
    rr, rz = dots((r, r), (r, z))
    it = 0
    limit = tol * tol * bb
    while rr > limit and it < max_iter:
        product(direction, work)
        (pq,) = dots((direction, work))
        if not pq > 0.0:            # lost positive definiteness (no Dirichlet in reach)
            break
        alpha = rz / pq
        x += alpha * direction
        r -= alpha * work
        z = minv * r
        rr, rz_new = dots((r, r), (r, z))
        direction = z + (rz_new / rz) * direction
        rz = rz_new
        it += 1
    domain.refresh_arrays(x)
    residual = float(np.sqrt(rr / bb))
    return SolveReport(it, residual, rr <= limit)
