"""Mirror pairs of a platform with planar base and planar top (half the paths of :mod:`gspfk.modes.homotopy`).

The reflection through the base plane maps the solutions of such a platform to solutions, so they
come in mirror pairs: the homotopy tracks one of each pair and reflects it for the other.
Conventions of :mod:`gspfk.modes.track` (Study coordinates ``z = (e, g)`` on the chart
``patch . e = 1``, lengths in the system's scaled units).
"""

from __future__ import annotations

import numpy as np

from .start import _qmul

__all__ = ["mirror_matrix_of", "mirror_pairs", "plane", "reflect"]


def plane(points):
    """``(unit normal, offset)`` of the plane through ``points (6, 3)``, or None where they are not coplanar."""
    c = points.mean(0)
    _, sv, vt = np.linalg.svd(points - c)
    return (vt[-1], float(vt[-1] @ c)) if sv[-1] <= 1e-9 * max(sv[0], 1e-300) else None


def reflect(Z, mirror, patch):
    """The reflection of solutions ``Z (..., 8)`` through a planar base, for a planar top.

    With ``c -> M_b c + m_b`` the reflection in the base plane and ``b -> M_t b + m_t`` the one in
    the top plane (which fixes the top points), the pose ``(R, x)`` maps to
    ``(M_b R M_t, M_b (R m_t + x) + m_b)``; in Study coordinates that is linear:
    ``e' = q_b e q_t``, ``g' = -q_b (g + e m_t / 2) q_t + m_b e' / 2`` (``q`` the unit normals as
    pure quaternions), rescaled to the chart. ``mirror`` is the map's ``(8, 8)`` matrix ``W``
    (``z' ~ z W``, from :func:`mirror_matrix_of`).
    """
    out = Z @ mirror
    return out / (out[..., :4] @ patch)[..., None]


def _matrix(qb, qt, mb, mt):
    """The linear map of :func:`reflect` as a matrix: its rows are the images of the unit vectors."""
    E = np.eye(8, dtype=np.complex128)
    e, g = E[:, :4], E[:, 4:]
    e2 = _qmul(_qmul(qb, e), qt)
    return np.concatenate([e2, -_qmul(_qmul(qb, g + _qmul(e, mt) / 2), qt) + _qmul(mb, e2) / 2], -1)


def mirror_matrix_of(base, top):
    """The ``(8, 8)`` matrix of :func:`reflect` for base and top points ``(6, 3)``, or None unless both are planar."""
    pb, pt = plane(base), plane(top)
    if pb is None or pt is None:
        return None
    q = [np.concatenate([[0.0], v[0]]).astype(np.complex128) for v in (pb, pt)]
    m = [np.concatenate([[0.0], 2 * v[1] * v[0]]).astype(np.complex128) for v in (pb, pt)]
    return _matrix(q[0], q[1], m[0], m[1])


def mirror_pairs(Z, mirror, patch):
    """``(tracked, partner)``: one solution of each mirror pair of ``Z (n, 8)`` and its partner; all of
    ``Z`` and an empty partner array where the solutions do not pair up."""
    M = reflect(Z, mirror, patch)
    d = np.abs(M[:, None] - Z[None]).max(-1)
    j = d.argmin(-1)
    # relative, like every other endpoint comparison: a pair near the null cone has coordinates ~100
    far = d.min(-1) > 1e-6 * (1 + np.abs(Z).max(-1))
    if not (np.sort(j) == np.arange(len(Z))).all() or (j == np.arange(len(Z))).any() or far.any():
        return np.arange(len(Z)), np.zeros(0, np.int64)
    rep = np.array([i for i in range(len(Z)) if i < j[i]])
    return rep, j[rep]
