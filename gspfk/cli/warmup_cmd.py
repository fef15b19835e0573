"""``gspfk warmup``: compile the kernels of exact FK and of ``assembly_modes`` ahead, once.

numba compiles each kernel on its first call and keeps the machine code in its disk cache: in a
fresh environment the first batched FK waits about 27 s (the Newton kernel, its vectorized lanes,
and the path tracker of the branch survey) and the first one-pose FK 4 s more, on the 2-core VM,
each behind a one-line notice; later processes load them in well under a second. This command
makes those first calls on the paper's platform, at a moment the user chooses (after ``pip
install``, in a container's build), and says how long each took. Where numba cannot write its
cache (a read-only install without ``NUMBA_CACHE_DIR``), every process compiles again, and it says
that instead.
"""

from __future__ import annotations

import time

from .common import out

__all__ = ["add"]


def add(sub) -> None:
    p = sub.add_parser(
        "warmup",
        help="compile exact FK's and assembly_modes' kernels now (once; numba's disk cache keeps them)",
        description=__doc__.split("\n\n")[1],
    )
    p.set_defaults(func=_warmup)


def _warmup(args) -> int:
    import torch

    from ..geometry import GSPGeometry
    from ..ik import inverse_kinematics
    from ..modes import track
    from ..modes.assembly import assembly_modes
    from ..newton import kernel, lanes
    from ..newton.first_call import cache_folder
    from ..sampling import sample_poses
    from ..solver.fk import forward_kinematics

    if not kernel.enabled():
        out("gspfk warmup: numba is not installed (or GSPFK_NO_NUMBA is set): nothing to compile; exact FK "
            "runs its torch loop")  # fmt: skip
        return 0
    geom = GSPGeometry.paper().to(dtype=torch.float64)
    p = sample_poses(64, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    legs = inverse_kinematics(geom, p.position_mm, p.rotation)
    steps = (
        ("exact FK of a batch (the Newton kernel, its lanes, the survey's path tracker)", lambda: forward_kinematics(
            geom, legs)),
        ("exact FK of one pose (the one-pose kernel)", lambda: forward_kinematics(geom, legs[0])),
        ("every assembly mode (the path tracker)", lambda: assembly_modes(geom, legs[0])),
    )  # fmt: skip
    for what, call in steps:
        t = time.perf_counter()
        call()
        out(f"{what}: {time.perf_counter() - t:.1f} s")
    folders = {cache_folder(k) for k in (kernel._compiled(), lanes._compiled(), track._compiled())}
    if None not in folders:
        out(f"ready: later processes load these kernels from numba's disk cache ({', '.join(sorted(folders))})")
    else:
        out("numba cannot write its disk cache here (set NUMBA_CACHE_DIR to a writable folder): every "
            "process compiles the kernels again")  # fmt: skip
    return 0
