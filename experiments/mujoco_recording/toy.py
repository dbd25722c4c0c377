"""The toy: its numbers from ``gyrofit.load_params()``, the stickers and the outline drawn here."""

from __future__ import annotations

import dataclasses

import numpy as np

import gyrofit


@dataclasses.dataclass(frozen=True)
class Toy:
    m_frame: float
    m_rotor: float
    I_frame: tuple
    I_rotor: tuple
    L: float
    g: float
    r_rot: float
    R_maj_rotor: float
    R_min_rotor: float
    h_rod: float
    R_sph: float
    R_maj_v_tor: float
    R_maj_H_tor: float
    R_min_v_tor: float
    R_min_H_tor: float
    params: dict

    @classmethod
    def load(cls) -> Toy:
        p = gyrofit.load_params()
        geo = p.geometry
        f = lambda v: float(np.asarray(v))  # noqa: E731
        return cls(
            m_frame=f(p.m_frame),
            m_rotor=f(p.m_rotor),
            I_frame=tuple(float(v) for v in np.asarray(p.I_frame)),
            I_rotor=tuple(float(v) for v in np.asarray(p.I_rotor)),
            L=f(p.L),
            g=f(p.g),
            r_rot=f(geo.r_rot),
            R_maj_rotor=f(geo.R_maj_rotor),
            R_min_rotor=f(geo.R_min_rotor),
            h_rod=f(geo.h_rod),
            R_sph=f(geo.R_sph),
            R_maj_v_tor=f(geo.R_maj_v_tor),
            R_maj_H_tor=f(geo.R_maj_H_tor),
            R_min_v_tor=f(geo.R_min_v_tor),
            R_min_H_tor=f(geo.R_min_H_tor),
            params=p.as_dict() if hasattr(p, "as_dict") else {},
        )

    def markers(self):
        """Body {3} positions and radii of the stickers (gyrofit's documented default layout)."""
        return {
            "tip": ((0.0, 0.0, self.h_rod), 1.35 * self.R_sph),
            "ring": ((0.0, self.R_maj_H_tor, self.L), 2.5 * self.R_min_H_tor),
        }

    def outline_points(self):
        """Points on the toy's outside in {3} (rotor included: it is symmetric about z3)."""
        u = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        c, s = np.cos(u), np.sin(u)
        pts = []
        rh = self.R_maj_H_tor + self.R_min_H_tor
        pts.append(np.stack([rh * c, rh * s, np.full_like(u, self.L)], -1))
        rv = self.R_maj_v_tor + self.R_min_v_tor
        pts.append(np.stack([rv * c, 0 * u, self.L + rv * s], -1))
        rr = self.R_maj_rotor + self.R_min_rotor
        for dz in (-self.R_min_rotor, self.R_min_rotor):
            pts.append(np.stack([rr * c, rr * s, np.full_like(u, self.L + dz)], -1))
        for pos, radius in self.markers().values():  # a great circle and the poles of each ball
            pts.append(np.asarray(pos) + radius * np.stack([c, s, 0 * u], -1))
            pts.append(np.asarray(pos)[None] + radius * np.array([[0, 0, 1.0], [0, 0, -1.0]]))
        return np.concatenate(pts)
