"""Preconditioned conjugate gradients for the symmetric positive definite pressure
systems of the schemes (kernels.ppe: the Morris/Cummins Laplacian ppe_coefficients /
ppe_matvec, and the nested divergence-of-gradient nested_gradient / nested_product),
matrix-free over the Domain interface.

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


def conjugate_gradients(domain, owned, product, preconditioner, unknown, b, x, tol,
                        max_iter) -> SolveReport:
    """Solve M x = b for the unknown particles by conjugate gradients, starting from x (the
    warm start; overwritten with the solution, halo rows refreshed, 0 on every other
    particle). `product(v, out)`: out = M v, refreshing v's halo first (0 outside the
    unknowns); `preconditioner`: the inverse of M's diagonal on the unknowns, 0 elsewhere;
    `owned`: the Domain's owned-row index; b: 0 outside the unknowns."""
    n = len(x)
    x[~unknown] = 0.0
    work = np.zeros(n)
    mine = np.zeros(n, dtype=bool)
    mine[owned] = True
    rows = np.flatnonzero(mine & unknown)    # the terms of every dot product

    def dots(*pairs):
        return domain.exact_sums([u[rows] * v[rows] for u, v in pairs])

    (bb,) = dots((b, b))
    if bb == 0.0:                    # no source: the solution is 0, exactly
        x[:] = 0.0
        return SolveReport(0, 0.0, True)
    product(x, work)
    r = np.where(unknown, b - work, 0.0)
    z = preconditioner * r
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
        z = preconditioner * r
        rr, rz_new = dots((r, r), (r, z))
        direction = z + (rz_new / rz) * direction
        rz = rz_new
        it += 1
    domain.refresh_arrays(x)
    residual = float(np.sqrt(rr / bb))
    return SolveReport(it, residual, rr <= limit)


def inverse_diagonal(diagonal, unknown):
    """The Jacobi preconditioner: 1 / diagonal on the unknowns with a positive diagonal."""
    return np.divide(1.0, diagonal, out=np.zeros(len(diagonal)),
                     where=unknown & (diagonal > 0.0))


def laplacian_product(domain, nb, coef, diag, d, unknown):
    """v -> (A + d) v with the Morris/Cummins Laplacian (kernels.ppe.ppe_matvec)."""
    def product(v, out):
        domain.refresh_arrays(v)
        ppe_matvec(nb, coef, diag, d, unknown, v, out)
    return product


def nested_operator(domain, particles, nb, kernels, kc, unknown, d):
    """v -> V (K + d) v with K v = -D(G v / rho), the nested operator of
    kernels.ppe nested_gradient / nested_product (`kernels`: the kernel set of the
    dimension, `kc` its constants), and the function v -> G v / rho."""
    p = particles
    g = np.zeros((p.n, p.dim))
    volume = p.mass / p.rho
    P = p.view()

    def gradient(v, out):
        domain.refresh_arrays(v)
        kernels.nested_gradient(P, nb, kc, v, out)

    def product(v, out):
        gradient(v, g)
        domain.refresh_arrays(g)
        kernels.nested_product(P, unknown, nb, kc, g, out)
        if d:
            out += d * volume * v
    return product, gradient
