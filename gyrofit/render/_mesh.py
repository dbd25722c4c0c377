"""The gyroscope as quad meshes built from ``params.geometry``, each part attached to one body.

Bodies: ``world`` (the support and, drawn as the background, the floor), ``frame`` (body {3}: the
rod from O to ``h_rod`` along z3, the horizontal torus in x3-y3 and the vertical torus in x3-z3,
both centred at G = (0, 0, L), the top and bottom knobs) and ``rotor`` (body {4}: the torus in
x4-y4 at G with a thin web and hub, which makes it read as the toy's disc). The bottom knob is
centred on O: it is the ball of the ball joint and sits in the support's cup.

Every face is a quad (a triangle repeats its last vertex) wound counter-clockwise seen from
outside, with the analytic surface normal at its centre. Closed surfaces only, so back faces can be
culled by their projected winding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from equinox import Module, field

from .._errors import InputError
from ..model._params import GyroParams

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float, Int

BODY_NAMES = ("world", "frame", "rotor")

# Surface appearance: base colour (BGR) and Phong coefficients (ambient, diffuse, specular,
# shininess). The frame is polished steel, the rotor anodised blue, the support dark plastic.
# All body colours are grey or blue so that the markers' saturated hues stand apart.
MATERIALS = {
    "steel": ((178, 178, 184), 0.34, 0.62, 0.55, 24.0),
    "rotor": ((170, 92, 38), 0.32, 0.72, 0.35, 18.0),
    "rotor_web": ((150, 84, 40), 0.30, 0.70, 0.25, 12.0),
    "support": ((58, 56, 54), 0.40, 0.65, 0.30, 14.0),
}


class Part(Module):
    """One closed surface in its body's coordinates.

    Attributes:
        name: e.g. ``rotor_torus``, ``marker:tip``.
        body: ``world``, ``frame`` or ``rotor``.
        vertices: corner points, metres.
        quads: four vertex indices per face, counter-clockwise seen from outside.
        normals: unit outward normal at each face's centre.
        bgr: base colour, 0..255.
        ambient, diffuse, specular, shininess: Phong coefficients.
    """

    name: str = field(static=True)
    body: str = field(static=True)
    vertices: Float[np.ndarray, "n 3"]
    quads: Int[np.ndarray, "m 4"]
    normals: Float[np.ndarray, "m 3"]
    bgr: tuple = field(static=True)
    ambient: float = field(static=True)
    diffuse: float = field(static=True)
    specular: float = field(static=True)
    shininess: float = field(static=True)


def _grid_quads(n_u: int, n_v: int, wrap_v: bool) -> Int[np.ndarray, "m 4"]:
    """Quads of a (u, v) vertex grid stored as ``index = i * n_v' + j``; u always wraps."""
    n_vv = n_v if wrap_v else n_v + 1
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    i1 = (i + 1) % n_u
    j1 = (j + 1) % n_vv if wrap_v else j + 1
    idx = lambda a, b: a * n_vv + b  # noqa: E731
    return np.stack([idx(i, j), idx(i1, j), idx(i1, j1), idx(i, j1)], axis=-1).reshape(-1, 4)


def torus(major: float, minor: float, n_major: int, n_minor: int):
    """A ring torus about z through the origin: (vertices, quads, normals)."""
    u = np.linspace(0, 2 * np.pi, n_major, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_minor, endpoint=False)
    U, V = np.meshgrid(u, v, indexing="ij")
    rho = major + minor * np.cos(V)
    verts = np.stack([rho * np.cos(U), rho * np.sin(U), minor * np.sin(V)], -1).reshape(-1, 3)
    quads = _grid_quads(n_major, n_minor, wrap_v=True)
    uc, vc = U + np.pi / n_major, V + np.pi / n_minor
    normals = np.stack([np.cos(vc) * np.cos(uc), np.cos(vc) * np.sin(uc), np.sin(vc)], -1)
    return verts, quads, normals.reshape(-1, 3)


def sphere(radius: float, n_lon: int, n_lat: int):
    """A UV sphere about the origin: (vertices, quads, normals); pole rows are triangles."""
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)
    LON, LAT = np.meshgrid(lon, lat, indexing="ij")
    unit = np.stack([np.cos(LAT) * np.cos(LON), np.cos(LAT) * np.sin(LON), np.sin(LAT)], -1)
    verts = radius * unit.reshape(-1, 3)
    quads = _grid_quads(n_lon, n_lat, wrap_v=False)
    lc, tc = LON[:, :-1] + np.pi / n_lon, LAT[:, :-1] + np.pi / (2 * n_lat)
    normals = np.stack([np.cos(tc) * np.cos(lc), np.cos(tc) * np.sin(lc), np.sin(tc)], -1)
    return verts, quads, normals.reshape(-1, 3)


def lathe(profile: Float[np.ndarray, "k 2"], n_around: int):
    """A closed surface of revolution about z from a (radius, z) profile running bottom to top.

    The profile should start and end on the axis (radius 0) so the surface is closed; each profile
    segment becomes a ring of quads with a flat normal (cylinders, cones, discs).
    """
    profile = np.asarray(profile, dtype=float)
    u = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    U, P = np.meshgrid(u, np.arange(len(profile)), indexing="ij")
    r, z = profile[P, 0], profile[P, 1]
    verts = np.stack([r * np.cos(U), r * np.sin(U), z], -1).reshape(-1, 3)
    quads = _grid_quads(n_around, len(profile) - 1, wrap_v=False)
    seg = np.diff(profile, axis=0)  # (dr, dz) per segment; outward normal is (dz, -dr)
    seg_n = np.stack([seg[:, 1], -seg[:, 0]], -1)
    seg_n /= np.linalg.norm(seg_n, axis=1, keepdims=True)
    uc = U[:, :-1] + np.pi / n_around
    nr, nz = seg_n[None, :, 0], seg_n[None, :, 1]
    normals = np.stack([nr * np.cos(uc), nr * np.sin(uc), np.broadcast_to(nz, uc.shape)], -1)
    return verts, quads, normals.reshape(-1, 3)


def _transform(mesh, rotation=None, offset=(0.0, 0.0, 0.0)):
    verts, quads, normals = mesh
    rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    return verts @ rotation.T + np.asarray(offset, dtype=float), quads, normals @ rotation.T


def make_part(name: str, body: str, mesh, material) -> Part:
    """Wrap a (vertices, quads, normals) mesh with a material (a ``MATERIALS`` entry or tuple)."""
    bgr, ka, kd, ks, shininess = MATERIALS[material] if isinstance(material, str) else material
    verts, quads, normals = mesh
    return Part(
        name=name,
        body=body,
        vertices=np.ascontiguousarray(verts, dtype=float),
        quads=np.ascontiguousarray(quads, dtype=np.int64),
        normals=np.ascontiguousarray(normals, dtype=float),
        bgr=tuple(float(c) for c in bgr),
        ambient=float(ka),
        diffuse=float(kd),
        specular=float(ks),
        shininess=float(shininess),
    )


# Rotation taking z to y (so a torus about z stands in the x-z plane, axis along y).
_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def support_height(params: GyroParams) -> float:
    """Height of the support from the floor to the pivot O, metres (the floor is at -this)."""
    return 0.75 * float(params.geometry.h_rod)


def rod_span(
    h_rod: float, r_rod: float, balls: Sequence[tuple[float, float]]
) -> tuple[float, float]:
    """Where the rod leaves the balls on its ends: ``(z_bottom, z_top)`` along its axis.

    The rod runs from 0 to ``h_rod``; a ball ``(z, radius)`` centred on the axis hides the rod
    within ``sqrt(radius**2 - r_rod**2)`` of its centre. Those hidden pieces are not drawn: faces
    that pass through another surface are what depth-sorting by face centre can get wrong.
    """
    bottom, top = 0.0, h_rod
    for z, radius in balls:
        if radius <= r_rod:
            continue
        inside = math.sqrt(radius * radius - r_rod * r_rod)
        if z < 0.5 * h_rod:
            bottom = max(bottom, z + inside)
        else:
            top = min(top, z - inside)
    if not top > bottom:
        raise InputError(
            f"the balls on the rod's ends leave none of it: rod {bottom:.4g} .. {top:.4g} m"
        )
    return bottom, top


def cylinder_profile(
    radius: float,
    z0: float,
    z1: float,
    n_along: int,
    breaks: Sequence[float] = (),
    fine: float = 0.0,
) -> np.ndarray:
    """A closed cylinder's profile from z0 to z1 in ``n_along`` bands (for depth sorting), cut at
    ``breaks``.

    With ``fine > 0`` the ends and the planes in ``breaks`` (where the cylinder meets another
    surface) are also cut ``fine`` either side, so that the bands next to a junction are thin and
    their centres' depth is the junction's own.
    """
    cuts = {z0, z1}
    for z in (z0, z1, *breaks):
        cuts.update((z - fine, z, z + fine))
    cuts = sorted(c for c in cuts if z0 <= c <= z1)
    band = (z1 - z0) / n_along
    edges = [z0]
    for a, b in zip(cuts[:-1], cuts[1:]):
        if b - a > 1e-9 * band:
            edges += list(np.linspace(a, b, max(1, round((b - a) / band)) + 1)[1:])
    return np.array([(0.0, z0)] + [(radius, z) for z in edges] + [(0.0, z1)])


def gyroscope_parts(
    params: GyroParams, detail: float = 1.0, balls: Sequence[tuple[float, float]] = ()
) -> list[Part]:
    """The toy's parts (without markers) for the geometry in ``params``.

    Arguments:
        params: the gyroscope; only ``geometry`` and ``L`` are used.
        detail: scales the number of segments (1 gives about 2 300 faces).
        balls: ``(z, radius)`` of further balls centred on the rod's axis at its ends (a marker on
            a knob): the rod stops at their surface too (:func:`rod_span`).

    Returns:
        A list of :class:`Part`: support (world), rod, tori and knobs (frame), rotor parts (rotor).
    """
    g = params.geometry
    r_rot, h_rod, R_sph = float(g.r_rot), float(g.h_rod), float(g.R_sph)
    L = float(params.L)
    n = lambda k: max(6, int(round(k * detail)))  # noqa: E731
    G = (0.0, 0.0, L)
    parts = []

    # Support under O: base plate on the floor, column, and a cup holding the bottom knob.
    floor_z = -support_height(params)
    base_r, base_h = 0.34 * h_rod, 0.05 * h_rod
    col_r = 0.065 * h_rod
    cup_r, cup_top, cup_bottom = 1.7 * R_sph, -0.35 * R_sph, -3.0 * R_sph
    profile = [
        (0.0, floor_z),
        (base_r, floor_z),
        (base_r, floor_z + base_h),
        (col_r, floor_z + base_h),
        (col_r, floor_z + base_h + 0.5 * (cup_bottom - floor_z - base_h)),
        (col_r, cup_bottom),
        (cup_r, cup_top),
        (0.0, cup_top),
    ]
    parts.append(make_part("support", "world", lathe(profile, n(32)), "support"))

    # Frame {3}.
    R_rot, r_tor = float(g.R_maj_rotor), float(g.R_min_rotor)
    hub_r, hub_half = 2.2 * r_rot, 0.8 * r_tor
    z0, z1 = rod_span(h_rod, r_rot, [(0.0, R_sph), (h_rod, R_sph), *balls])
    # The rod passes through the rotor's hub and the vertical ring's tube (at G -+ its radius).
    R_v = float(g.R_maj_v_tor)
    rod = cylinder_profile(
        r_rot, z0, z1, 12, breaks=(L - hub_half, L + hub_half, L - R_v, L + R_v), fine=0.25 * r_rot
    )
    parts.append(make_part("rod", "frame", lathe(rod, n(12)), "steel"))
    parts.append(
        make_part(
            "horizontal_torus",
            "frame",
            _transform(torus(float(g.R_maj_H_tor), float(g.R_min_H_tor), n(72), n(8)), offset=G),
            "steel",
        )
    )
    parts.append(
        make_part(
            "vertical_torus",
            "frame",
            _transform(torus(float(g.R_maj_v_tor), float(g.R_min_v_tor), n(64), n(8)), _Z_TO_Y, G),
            "steel",
        )
    )
    for name, z in (("top_knob", h_rod), ("bottom_knob", 0.0)):
        parts.append(
            make_part(
                name, "frame", _transform(sphere(R_sph, n(14), n(8)), offset=(0, 0, z)), "steel"
            )
        )

    # Rotor {4}: torus, a thin web out to the tube and a hub around the rod.
    parts.append(
        make_part(
            "rotor_torus", "rotor", _transform(torus(R_rot, r_tor, n(56), n(12)), offset=G), "rotor"
        )
    )
    # The web meets the tube just inside its inner equator, so the two barely overlap on screen
    # (overlapping faces are where depth sorting by face centre can go wrong).
    web_half = 0.15 * r_tor
    web_out = R_rot - 0.97 * r_tor
    rings = np.linspace(hub_r, web_out, 6)
    web = (
        [(0.0, L - web_half)]
        + [(r, L - web_half) for r in rings]
        + [(r, L + web_half) for r in rings[::-1]]
        + [(0.0, L + web_half)]
    )
    parts.append(make_part("rotor_web", "rotor", lathe(web, n(48)), "rotor_web"))
    parts.append(
        make_part(
            "rotor_hub",
            "rotor",
            lathe(cylinder_profile(hub_r, L - hub_half, L + hub_half, 2), n(16)),
            "steel",
        )
    )
    return parts
