"""MJCF (MuJoCo) model of the platform: six U-P-S legs closed on a free platform.

MuJoCo's bodies form a tree, so each closed chain of the GSP is cut at its top hinge and closed
again by an equality constraint:

* ``leg{i}_cyl``: the cylinder, a body at A_i whose local z axis is the leg's home direction
  ``u_i = (b_i - a_i) / ||b_i - a_i||``; the universal joint is two hinges, ``leg{i}_u1`` about
  the local x axis and ``leg{i}_u2`` about the local y axis (both zero at home);
* ``leg{i}_rod``: the piston, a child of the cylinder on the prismatic joint ``leg{i}_slide``
  (along the local z axis); its value is the **displacement** ``l_i - l_i^home`` in metres
  (eq. (2)), so that ``qpos0`` (all zero) is the assembled home pose;
* the spherical joint at B_i: ``<connect>`` equality ``leg{i}_top`` between the tip of the rod
  (``0 0 l_i^home`` in its frame) and the platform, which hangs off the world by a free joint;
* ``leg{i}_act``: a position servo on each slide, ``force = kp (ctrl - q) - kv qdot``.

The platform body's frame is the base frame at home (its geoms and the sites ``top{i}`` sit at the
home coordinates b_i). Its pose ``(t, Q)`` in MuJoCo places b at ``Q b + t``; gspfk's pose places
it at ``R (b - p) + p + x`` (eq. (4), pivot p), so ``R = Q`` and ``x = t - p + R p``
(:func:`pose_from_body`). Gravity is off (a servo holding a load would sit where its stiffness
puts it, not at the commanded length); turn it on in ``<option>`` to study loads.

Lengths in an MJCF are metres; everything else in gspfk is millimetres. The stroke of a
:class:`~gspfk.platform.Platform` with leg limits becomes the slide's range and the servo's
``ctrlrange``; joint-angle limits (cones about an axis) have no MJCF counterpart on a pair of hinges
and are left to :func:`gspfk.platform.limit_margins`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .geometry import GSPGeometry
from .ik import as_rotation_matrix, check_leg_lengths
from .platform import Platform, as_geometry

__all__ = ["MJCF_SERVO", "leg_controls", "make_mjcf", "pose_from_body", "settle"]

#: The servo, mass and solver settings of :func:`make_mjcf`, chosen so that the model settles onto a
#: commanded pose to well under 0.1 mm within a second of simulated time (tests/test_mjcf.py),
#: on the paper's 3 m platform and on one 5x smaller: stiff servos, about critically damped on
#: these masses (``kv`` must stay below ``2 m / timestep`` of the lightest part, or the explicit
#: damping goes unstable: 400 N s/m on 50 g parts did), stiff equality constraints (``solref``
#: time constant 4 ms, twice ``timestep`` at least), Newton's solver to a tight tolerance.
MJCF_SERVO = {
    "kp_n_per_m": 1.0e4,
    "kv_n_s_per_m": 2.0e2,
    "leg_part_mass_kg": 0.2,
    "platform_mass_kg": 2.0,
    "timestep_s": 1.0e-3,
    "hinge_damping": 0.05,
    "solref": "0.004 1",
    "solimp": "0.99 0.999 0.0001",
}


def _f(v: float) -> str:
    return f"{v:.9g}" if v != 0 else "0"


def _v(p) -> str:
    return " ".join(_f(float(c)) for c in p)


def _unpack(geom_or_platform):
    """(geometry, stroke (min, max) (6,) mm each or None, name) of a GSPGeometry or a Platform."""
    geom, _, limits = as_geometry(geom_or_platform)
    if not isinstance(geom, GSPGeometry):
        raise TypeError(f"geom must be a GSPGeometry or a gspfk.Platform, got {type(geom_or_platform).__name__}")
    stroke = None
    if limits is not None and limits.leg_min_mm and limits.leg_max_mm:
        stroke = (np.array(limits.leg_min_mm), np.array(limits.leg_max_mm))
    name = geom_or_platform.name if isinstance(geom_or_platform, Platform) else "gsp_6ups"
    return geom, stroke, name


def _xml_name(name: str) -> str:
    """A model name safe in an XML attribute: letters, digits, ``-_.``; anything else becomes ``_``."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name))


def _size_m(A: np.ndarray, B: np.ndarray) -> float:
    pts = np.concatenate([A, B])
    return float(np.linalg.norm(pts - pts.mean(0), axis=-1).max())


def _leg_xml(i: int, a, b, L: float, r: float, stroke_m, mass_kg: float) -> list[str]:
    u = (b - a) / L
    # each part's mass sits at the hinge or the tip, where the dynamics of settling care least
    inertia = f'<inertial pos="0 0 0" mass="{_f(mass_kg)}" diaginertia="{_v([1e-3 * mass_kg] * 3)}"/>'
    slide_range = ""
    if stroke_m is not None:
        slide_range = f' limited="true" range="{_f(stroke_m[0][i] - L)} {_f(stroke_m[1][i] - L)}"'
    n = i + 1
    return [
        f'    <body name="leg{n}_cyl" pos="{_v(a)}" zaxis="{_v(u)}">',
        f"      {inertia}",
        f'      <joint name="leg{n}_u1" type="hinge" axis="1 0 0"/>',
        f'      <joint name="leg{n}_u2" type="hinge" axis="0 1 0"/>',
        f'      <geom type="capsule" fromto="0 0 0 0 0 {_f(0.55 * L)}" size="{_f(r)}" material="cylinder"/>',
        f'      <body name="leg{n}_rod">',
        f"        {inertia}",
        f'        <joint name="leg{n}_slide" type="slide" axis="0 0 1"{slide_range}/>',
        f'        <geom type="capsule" fromto="0 0 {_f(0.45 * L)} 0 0 {_f(L)}" size="{_f(0.6 * r)}" material="rod"/>',
        f'        <site name="leg{n}_tip" pos="0 0 {_f(L)}" size="{_f(1.5 * r)}"/>',
        "      </body>",
        "    </body>",
    ]


def _platform_xml(B: np.ndarray, r: float, size: float, mass_kg: float) -> list[str]:
    inertia = _v([0.1 * mass_kg * size**2] * 3)
    out = ['    <body name="platform">', '      <freejoint name="platform_free"/>']
    out.append(f'      <inertial pos="{_v(B.mean(0))}" mass="{_f(mass_kg)}" diaginertia="{inertia}"/>')
    for i in range(6):
        j = (i + 1) % 6
        out.append(f'      <geom type="capsule" fromto="{_v(B[i])} {_v(B[j])}" size="{_f(0.6 * r)}" material="top"/>')
        out.append(f'      <site name="top{i + 1}" pos="{_v(B[i])}" size="{_f(1.5 * r)}"/>')
    return out + ["    </body>", "  </worldbody>"]


def _closure_xml(home: np.ndarray, stroke_m, settings: dict) -> list[str]:
    """The spherical joints (``connect`` equalities, anchored at the rod tips) and the servos."""
    out = ["  <equality>"]
    for i in range(6):
        n = i + 1
        out.append(f'    <connect name="leg{n}_top" body1="leg{n}_rod" body2="platform" anchor="0 0 {_f(home[i])}"/>')
    out += ["  </equality>", "  <actuator>"]
    kp, kv = _f(settings["kp_n_per_m"]), _f(settings["kv_n_s_per_m"])
    for i in range(6):
        ctrl = ""
        if stroke_m is not None:
            ctrl = f' ctrlrange="{_f(stroke_m[0][i] - home[i])} {_f(stroke_m[1][i] - home[i])}"'
        out.append(f'    <position name="leg{i + 1}_act" joint="leg{i + 1}_slide" kp="{kp}" kv="{kv}"{ctrl}/>')
    return out + ["  </actuator>", "</mujoco>", ""]


def make_mjcf(geom, name: str | None = None, *, servo: dict | None = None) -> str:
    """The MJCF text of a platform (deterministic: the same platform gives the same bytes).

    Args:
        geom: a :class:`~gspfk.geometry.GSPGeometry` or a :class:`~gspfk.platform.Platform` (its
            stroke becomes the slides' range and the servos' ``ctrlrange``).
        name: the model's name (default: the platform's name, or ``gsp_6ups``).
        servo: overrides of :data:`MJCF_SERVO`.

    Returns:
        The XML text; ``mujoco.MjModel.from_xml_string(text)`` loads it.
    """
    g, stroke, default_name = _unpack(geom)
    settings = {**MJCF_SERVO, **(servo or {})}
    unknown = set(settings) - set(MJCF_SERVO)
    if unknown:
        raise ValueError(f"servo: unknown keys {sorted(unknown)}; known: {sorted(MJCF_SERVO)}")
    A = g.base_points_mm.double().cpu().numpy() / 1000
    B = g.top_points_mm.double().cpu().numpy() / 1000
    home = np.linalg.norm(B - A, axis=-1)
    size = _size_m(A, B)
    r = 0.0125 * size  # leg radius: 18 mm on the paper's 1.44 m platform, as the meshcat scene
    stroke_m = None if stroke is None else (stroke[0] / 1000, stroke[1] / 1000)
    out = [
        f'<mujoco model="{_xml_name(name or default_name)}">',
        "  <!-- Generated by gspfk.mjcf.make_mjcf; slides are displacements from home (m). -->",
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{_f(settings["timestep_s"])}" gravity="0 0 0" integrator="implicitfast" '
        'solver="Newton" iterations="100" tolerance="1e-12"/>',
        f'  <default><joint damping="{_f(settings["hinge_damping"])}"/>'
        f'<equality solref="{settings["solref"]}" solimp="{settings["solimp"]}"/>'
        '<geom contype="0" conaffinity="0"/></default>',
        "  <asset>",
        '    <material name="base" rgba="0.45 0.45 0.45 1"/><material name="top" rgba="0.2 0.4 0.8 1"/>',
        '    <material name="cylinder" rgba="0.6 0.6 0.6 1"/><material name="rod" rgba="0.85 0.55 0.2 1"/>',
        "  </asset>",
        "  <worldbody>",
        f'    <light pos="0 0 {_f(4 * size)}" dir="0 0 -1"/>',
    ]
    for i in range(6):
        j = (i + 1) % 6
        out.append(f'    <geom type="capsule" fromto="{_v(A[i])} {_v(A[j])}" size="{_f(0.6 * r)}" material="base"/>')
    for i in range(6):
        out += _leg_xml(i, A[i], B[i], float(home[i]), r, stroke_m, settings["leg_part_mass_kg"])
    out += _platform_xml(B, r, size, settings["platform_mass_kg"])
    out += _closure_xml(home, stroke_m, settings)
    return "\n".join(out)


def leg_controls(geom, leg_lengths_mm) -> np.ndarray:
    """The servo targets (``data.ctrl``) that command leg lengths: ``(..., 6)`` mm -> ``(..., 6)``
    slide displacements from home in metres."""
    g, _, _ = _unpack(geom)
    legs = check_leg_lengths(torch.as_tensor(leg_lengths_mm, dtype=torch.float64))
    return ((legs - g.home_leg_lengths_mm.double().cpu()) / 1000).numpy()


def pose_from_body(geom, xpos_m, xmat) -> tuple[torch.Tensor, torch.Tensor]:
    """gspfk's pose ``(position_mm (3,), rotation (3, 3))`` of the platform body's ``xpos`` (m) and
    ``xmat`` (9 numbers, row-major): ``R = Q``, ``x = t - p + R p`` (eq. (4) with pivot p)."""
    g, _, _ = _unpack(geom)
    R = torch.as_tensor(np.asarray(xmat, dtype=np.float64).reshape(3, 3))
    as_rotation_matrix(R)  # refuses anything that is not a rotation
    p = g.pivot_mm.double().cpu()
    t_mm = torch.as_tensor(np.asarray(xpos_m, dtype=np.float64)) * 1000
    if not math.isfinite(float(t_mm.abs().sum())):
        raise ValueError("xpos_m contains NaN or inf values (the simulation diverged)")
    return t_mm - p + R @ p, R


def settle(geom, leg_lengths_mm, *, ramp_s: float = 0.3, duration_s: float = 1.5, xml: str | None = None):
    """Simulate the MJCF of ``geom`` from home while its servos follow a smooth ramp (smoothstep over
    ``ramp_s``) to ``leg_lengths_mm``, then hold them until ``duration_s``; needs ``mujoco``
    (``pip install gspfk[sim]``).

    A step command would throw the light legs about (forces of ``kp`` times the whole stroke); the
    ramp keeps the model near the closed configuration all the way.

    Returns:
        ``(position_mm (3,), rotation (3, 3), legs_mm (6,))``: the platform's pose (gspfk's
        convention) and the distances between the base hinges and the rod tips at the end.
    """
    import mujoco

    if not (0 < ramp_s <= duration_s < math.inf):
        raise ValueError(f"ramp_s and duration_s need 0 < ramp_s <= duration_s, got {ramp_s}, {duration_s}")
    g, _, _ = _unpack(geom)
    model = mujoco.MjModel.from_xml_string(xml if xml is not None else make_mjcf(geom))
    data = mujoco.MjData(model)
    target = leg_controls(g, leg_lengths_mm)
    if target.shape != (6,):
        raise ValueError(f"leg_lengths_mm must have shape (6,), got {tuple(target.shape)}")
    for _ in range(int(round(duration_s / model.opt.timestep))):
        s = min(1.0, data.time / ramp_s)
        data.ctrl[:] = s * s * (3 - 2 * s) * target
        mujoco.mj_step(model, data)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    site = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"leg{i}_tip") for i in range(1, 7)]
    tips = data.site_xpos[site]
    legs = np.linalg.norm(tips - g.base_points_mm.double().cpu().numpy() / 1000, axis=-1) * 1000
    x, R = pose_from_body(g, data.xpos[body], data.xmat[body])
    return x, R, torch.from_numpy(legs)
