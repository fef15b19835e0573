"""The solver's caches per platform and box: the key (the geometry's values and the box) and a
bounded store, shared by the branch survey (:func:`gspfk.solver.branch.branch_survey`) and the leg
bounds of the second tries (:func:`gspfk.solver.policy.box_leg_bounds`).

The key is made of the geometry's values, not the object: ``forward_kinematics`` makes a new
geometry object (``geom.to(dtype, device)``) on every call, and a geometry changed in place gets a
new key.
"""

from __future__ import annotations

import torch

__all__ = ["MAX_ENTRIES", "cache_key", "remember"]

#: Entries a cache keeps; the oldest is dropped beyond (a process rarely meets more platforms and boxes).
MAX_ENTRIES = 32


def cache_key(g, box) -> tuple:
    """The key of a cache per platform and box: the geometry's values (whatever its dtype or device) and the box."""
    pts = torch.cat([g.base_points_mm.reshape(-1), g.top_points_mm.reshape(-1), g.pivot_mm.reshape(-1)])
    return pts.detach().double().cpu().numpy().tobytes(), box


def remember(cache: dict, key, make):
    """``cache[key]``, made by ``make()`` where it is missing; beyond :data:`MAX_ENTRIES` the oldest
    entry is dropped first."""
    if key not in cache:
        if len(cache) >= MAX_ENTRIES:
            cache.pop(next(iter(cache)))
        cache[key] = make()
    return cache[key]
