"""The result of :func:`~gspfk.solver.fk.forward_kinematics`: the pose, and where each answer stands."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..ik import Pose
from ..platform import LimitMargins
from ..rotations import matrix_to_quaternion

__all__ = ["FKSolution"]


@dataclass
class FKSolution:
    """Result of :func:`~gspfk.solver.fk.forward_kinematics`, batched like the leg lengths ``(...)``.

    Attributes:
        position_mm: ``(..., 3)``.
        rotation: ``(..., 3, 3)``.
        converged: ``(...)`` bool: the max leg residual of the solve fell below ``tol_mm``. A pose
            with ``converged = False`` is the last iterate, *not* a solution.
        iterations: ``(...)`` int: Newton steps of the solve that produced the returned pose (for a pose
            solved again by a second try, that try's), at most ``max_iter``.
        residual_mm: ``(...)`` ``max_i abs(l_i(pose) - l_i)`` over the six legs of the pose *as returned*
            (in the dtype of the leg lengths), mm.
        ambiguous: ``(...)`` bool: the leg lengths do not determine the pose here. Either another
            solution with the same legs lies within reach: inside the workspace (the box, and with
            a :class:`~gspfk.platform.Platform` its stroke and joint limits: only feasible
            solutions count) or, where the certified modes decided the answer, just outside it
            (the box grown by :data:`gspfk.solver.branch.NEAR_MARGIN`, within the limits), where a
            platform that strays from its box may be; or the pose sits on the singular surface
            det J = 0 (J numerically singular). Decided by the certified modes wherever the
            answer's branch is not certain (:mod:`gspfk.solver.branch`). About 3 poses in 10,000
            of the Table 1 box are ambiguous (``python -m benchmarks.bench_fk`` counts them);
            ``gspfk.assembly_modes`` lists every solution.
        in_workspace: ``(...)`` bool: the returned pose lies in the workspace: inside the box and,
            with a Platform that has limits, within them (a geometric test of the pose returned,
            converged or not; every pose where ``box=None`` and no limits are given).
        second_tries: ``(...)`` bool: the pose was worked on beyond the first solve: solved again
            from starts in the box (it did not converge, or converged far outside the workspace),
            or its branch decided by the certified modes (:mod:`gspfk.solver.policy`).
        feasible: ``(...)`` bool: the returned pose respects the stroke and joint limits of the
            :class:`~gspfk.platform.Platform` it was solved for (all True without limits).
        limit_margins: the margins of the returned pose to each limit
            (:class:`~gspfk.platform.LimitMargins`, each ``(..., 6)``; negative where violated), or
            ``None`` without limits.

    The promise, **exact or flagged**: where the true pose lies in the workspace, a converged
    answer with ``in_workspace`` True and ``ambiguous`` False is that pose (to ``tol_mm``), on any
    platform and in any units (``python -m benchmarks.bench_heldout``). An answer outside the
    workspace is a solution of the legs, but no branch is promised there. Where the true pose lies
    just outside the workspace the answer is, as measured, exact, flagged or marked outside it: 0
    silent answers in 400,000 poses just outside the paper's box and the non-planar platform's, and
    in 40,000 just outside each of six other held-out platforms (``bench_heldout --n-outside``).
    """

    position_mm: torch.Tensor
    rotation: torch.Tensor
    converged: torch.Tensor
    iterations: torch.Tensor
    residual_mm: torch.Tensor
    ambiguous: torch.Tensor | None = None
    in_workspace: torch.Tensor | None = None
    second_tries: torch.Tensor | None = None
    feasible: torch.Tensor | None = None
    limit_margins: LimitMargins | None = None

    def __post_init__(self) -> None:
        if self.ambiguous is None:
            self.ambiguous = torch.zeros_like(self.converged)
        if self.in_workspace is None:
            self.in_workspace = torch.ones_like(self.converged)
        if self.second_tries is None:
            self.second_tries = torch.zeros_like(self.converged)
        if self.feasible is None:
            self.feasible = torch.ones_like(self.converged)

    @property
    def quaternion(self) -> torch.Tensor:
        """``(..., 4)`` wxyz."""
        return matrix_to_quaternion(self.rotation)

    @property
    def pose(self) -> Pose:
        """``(position_mm, rotation)``."""
        return Pose(self.position_mm, self.rotation)

    def __len__(self) -> int:
        return self.converged.numel()

    def __repr__(self) -> str:
        n = self.converged.numel()
        k = int(self.converged.sum())
        a = int(self.ambiguous.sum())
        it = self.iterations.double().mean().item() if n else float("nan")
        return (
            f"FKSolution(batch={tuple(self.converged.shape)}, converged={k}/{n}, ambiguous={a}, "
            f"mean_iterations={it:.2f})"
        )
