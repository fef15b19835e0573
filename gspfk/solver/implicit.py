"""The implicit-function derivatives of an FK solve: the converged poses again, now differentiable.

:func:`gspfk.solver.fk.forward_kinematics` solves without autograd; where the legs or the hinge
points require gradients, :func:`implicit_function_steps` gives the solution back carrying
``d pose / d l* = J^{-1}`` (and exact second derivatives).
"""

from __future__ import annotations

import warnings

import torch

from ..ik import jacobian_from_vectors, leg_vectors
from ..rotations import so3_exp

__all__ = ["implicit_function_steps"]


def implicit_function_steps(g, tgt, x, R, converged, ambiguous=None):
    """The converged poses again, now carrying implicit-function derivatives to second order.

    Step 1 is a Newton step with J held constant: its value is the solution and its derivative
    d pose / d l* = J^{-1} is exact. Step 2 is a full Newton step (J with its graph) from that:
    Newton's map has zero derivative at a root, so step 2 keeps the first derivative and makes the
    second exact too (``create_graph=True`` gives true Hessians, not the zeros a constant J would).
    A pose that did not converge keeps the plain solve's value, without derivative: there the
    steps would move it (arbitrarily far) and J^{-1} means nothing. So does a pose where J is
    singular (on the singular surface d pose / d l* does not exist: a zero gradient and a warning,
    never NaN). ``ambiguous (n,)``: poses flagged ambiguous get their derivative, of the branch
    returned, with a warning that another pose has the same legs.
    """
    n = converged.numel()
    idx = converged.nonzero().squeeze(-1)
    with torch.no_grad():
        J0 = jacobian_from_vectors(leg_vectors(g, x[idx], R[idx]))
        cond = torch.linalg.cond(J0) if idx.numel() else J0.new_zeros(0)
    singular = ~torch.isfinite(cond) | (cond > 1.0 / torch.finfo(J0.dtype).eps)
    n_bad, n_singular = n - idx.numel(), int(singular.sum())
    idx = idx[~singular]
    if n_bad:
        warnings.warn(
            f"forward_kinematics: {n_bad} of {n} poses did not converge; they are returned "
            "as without gradients, and their gradient is zero (it exists only at a solution)",
            RuntimeWarning,
            stacklevel=5,
        )
    if n_singular:
        warnings.warn(
            f"forward_kinematics: {n_singular} of {n} poses lie on the singular surface (J singular to working "
            "precision): d pose / d legs does not exist there; they are returned without gradients (zero)",
            RuntimeWarning,
            stacklevel=5,
        )
    n_amb = 0 if ambiguous is None else int((ambiguous.to(converged.device) & converged).sum())
    if n_amb:
        warnings.warn(
            f"forward_kinematics: {n_amb} of {n} poses are ambiguous (another pose has the same legs in or "
            "just outside the workspace): their gradients are those of the branch returned",
            RuntimeWarning,
            stacklevel=5,
        )
    xs, Rs, t, J = x[idx], R[idx], tgt[idx], J0[~singular]
    r = leg_vectors(g, xs, Rs).lengths_mm - t  # g came from geom.to(): it carries geom's graph
    step = torch.linalg.solve_ex(J, -r.unsqueeze(-1))[0].squeeze(-1)
    x1, R1 = xs + step[:, :3], so3_exp(step[:, 3:]) @ Rs
    v1 = leg_vectors(g, x1, R1)
    step = torch.linalg.solve_ex(jacobian_from_vectors(v1), -(v1.lengths_mm - t).unsqueeze(-1))[0].squeeze(-1)
    x2, R2 = x1 + step[:, :3], so3_exp(step[:, 3:]) @ R1
    return x.index_put((idx,), x2), R.index_put((idx,), R2)
