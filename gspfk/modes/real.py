"""The real modes of many leg sets from the homotopy, polished by Newton: the step that
:func:`gspfk.modes.assembly.assembly_modes` and the certified branch decisions of exact FK
(:func:`gspfk.solver.branch.certified_check`) share.

:func:`gspfk.modes.homotopy.solve_all` returns every finite complex endpoint; the real ones are
turned into poses and polished by plain Newton to ``tol_mm``. A real
endpoint that Newton cannot polish breaks its set's certificate. With ``boxes``, the polish's
compiled pass (:func:`gspfk.newton.kernel.newton_solve_kernel`) also says which modes lie in each
of two boxes, as :meth:`gspfk.workspace.WorkspaceBox.contains` tests them.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from ..newton import kernel as newton_kernel
from ..newton.kernel import IN_BOX, NEAR
from ..newton.lean import box_edges
from ..newton.loop import newton_solve
from ..workspace import WorkspaceBox
from . import homotopy

__all__ = ["RealModes", "real_modes"]


class RealModes(NamedTuple):
    """What :func:`real_modes` returns for ``B`` leg sets and ``M`` real endpoints.

    Attributes:
        position_mm: ``(M, 3)``, the polished modes.
        rotation: ``(M, 3, 3)``.
        owner: ``(M,)`` int64, the leg set of each mode.
        ok: ``(M,)`` bool, polished to ``tol_mm``.
        complete: ``(B,)`` bool, each set's certificate (False where a mode missed ``tol_mm``).
        n_complex: ``(B,)`` NumPy int, the distinct complex solutions found.
        in_box: ``(M,)`` bool, inside the first of ``boxes`` (``None`` without boxes).
        near: ``(M,)`` bool, inside the second of ``boxes`` (``None`` without boxes).
    """

    position_mm: torch.Tensor
    rotation: torch.Tensor
    owner: torch.Tensor
    ok: torch.Tensor
    complete: torch.Tensor
    n_complex: object
    in_box: torch.Tensor | None
    near: torch.Tensor | None


def real_modes(g, legs: torch.Tensor, tol_mm: float, boxes: tuple[WorkspaceBox, WorkspaceBox] | None = None,
               ) -> RealModes:  # fmt: skip
    """Every real mode of each leg set ``legs (B, 6)`` (float64 CPU, as ``g``), polished to ``tol_mm``
    (at most 20 Newton steps); with ``boxes`` ``(box, grown)``, where each mode lies."""
    res = homotopy.solve_all(g.base_points_mm.numpy(), (g.top_points_mm - g.pivot_mm).numpy(), g.pivot_mm.numpy(),
                             legs.numpy())  # fmt: skip
    b_idx, k_idx = res.real.nonzero()
    x = torch.from_numpy(res.position_mm.real[b_idx, k_idx])
    # no orthonormalize: R(e) is complex-orthogonal (R^T R = I with the bilinear transpose), so the
    # real part of one whose imaginary part is below the homotopy's 1e-8 has Re^T Re = I + Im^T Im:
    # orthonormal to 1e-16 plus rounding (1.1e-15 at most over 72,716 modes of 10,000 Table 1 sets)
    R = torch.from_numpy(res.rotation.real[b_idx, k_idx])
    owner = torch.from_numpy(b_idx)
    opts = dict(tol_mm=tol_mm, max_iter=20, method="newton", det_min=1e-12, damping=1e-3)
    in_box = near = None
    with torch.no_grad():
        if boxes is not None and newton_kernel.enabled():
            edges = box_edges(*boxes)
            x, R, err, _, _, flags = newton_kernel.newton_solve_kernel(g, legs[owner], x, R, edges=edges, **opts)
            in_box, near = (flags & IN_BOX) != 0, (flags & NEAR) != 0
        else:
            x, R, err, _ = newton_solve(g, legs[owner], x, R, **opts)
            if boxes is not None:
                in_box, near = boxes[0].contains(x, R), boxes[1].contains(x, R)
    ok = err < tol_mm
    complete = res.complete.copy()
    complete[b_idx[~ok.numpy()]] = False
    return RealModes(x, R, owner, ok, torch.from_numpy(complete), res.n_complex, in_box, near)
