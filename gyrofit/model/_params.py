"""Physical parameters of a toy gyroscope: loading, derivation (the study's section 1.1) and checks.

The study models two rigid bodies. The *frame* is a horizontal torus, a vertical torus and a rod of
radius ``r_rot`` and height ``h_rod``, welded and centred at G; the *rotor* is a solid torus turning
about the frame's axis at G. Masses come from densities: the rotor's rod is counted with the frame,
and every part of the frame shares one density. Inertia tensors are about G, principal, diagonal in
the body's own frame ({3} for the frame, {4} for the rotor).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
from equinox import Module

from .._errors import ParamsError, ParamsWarning
from .._runtime.arrays import float64
from .._runtime.data import data_path
from ..quantities import FRICTION_NAMES, QUANTITIES

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float

MEASURED_KEYS = (
    "m_rotor_g",
    "r_rot_mm",
    "R_maj_rotor_mm",
    "R_min_rotor_mm",
    "m_frame_g",
    "h_rod_mm",
    "H_rot_mm",
    "R_sph_mm",
    "R_maj_v_tor_mm",
    "R_maj_H_tor_mm",
    "R_min_v_tor_mm",
    "R_min_H_tor_mm",
)
# The [derived] and [dissipation] tables' keys: the parameters by their fields' keys
# (gyrofit.quantities), the dampings in a table of their own.
_BY_KEY = {q.file_key: q for q in QUANTITIES.values() if q.kind == "parameter"}
DISSIPATION_KEYS = tuple(_BY_KEY[f"{name}_Nms"].file_key for name in FRICTION_NAMES)
DERIVED_KEYS = tuple(key for key in _BY_KEY if key not in DISSIPATION_KEYS)
STANDARD_GRAVITY = 9.81  # the study's value, m/s^2


class Geometry(Module):
    """Dimensions of the toy in metres (Table 1), used for drawing and marker positions."""

    r_rot: Float[Array, ""]
    R_maj_rotor: Float[Array, ""]
    R_min_rotor: Float[Array, ""]
    h_rod: Float[Array, ""]
    H_rot: Float[Array, ""]
    R_sph: Float[Array, ""]
    R_maj_v_tor: Float[Array, ""]
    R_maj_H_tor: Float[Array, ""]
    R_min_v_tor: Float[Array, ""]
    R_min_H_tor: Float[Array, ""]


class GyroParams(Module):
    """Everything the equations of motion need, in SI units; a pytree (jit/vmap/grad-friendly).

    Attributes:
        m_frame: frame mass including the rotor's rod, kg.
        m_rotor: rotor torus mass, kg.
        I_frame: principal inertia of the frame about G in {3}, ``[xx, yy, zz]``, kg m^2.
        I_rotor: principal inertia of the rotor about G in {4}, ``[xx, yy, zz]``, kg m^2.
        L: distance from the pivot O to G along the axis, m.
        g: gravitational acceleration, m/s^2.
        bearing_damping: viscous torque coefficient of the rotor bearing, N m s (0 = frictionless).
        pivot_damping: viscous torque coefficient of the ball joint at O, N m s (0 = frictionless).
        geometry: the toy's dimensions (drawing only; the dynamics use the values above).
    """

    m_frame: Float[Array, ""]
    m_rotor: Float[Array, ""]
    I_frame: Float[Array, "3"]
    I_rotor: Float[Array, "3"]
    L: Float[Array, ""]
    g: Float[Array, ""]
    bearing_damping: Float[Array, ""]
    pivot_damping: Float[Array, ""]
    geometry: Geometry

    @property
    def m_total(self) -> Float[Array, ""]:
        return self.m_frame + self.m_rotor

    def replace(self, **changes: Any) -> GyroParams:
        """A copy with some fields changed, e.g. ``params.replace(L=0.05)``."""
        changes = {k: float64(v) for k, v in changes.items()}
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """Plain SI values (floats and lists) for JSON sidecars and reports."""
        out: dict[str, Any] = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, Geometry):
                out["geometry_m"] = {
                    f.name: float(getattr(value, f.name)) for f in dataclasses.fields(value)
                }
            else:
                arr = np.asarray(value)
                out[field.name] = arr.tolist() if arr.ndim else float(arr)
        return out


def torus_volume(major: float, minor: float) -> float:
    """Volume of a solid torus, 2 pi^2 R r^2."""
    return 2.0 * math.pi**2 * major * minor**2


def torus_inertia_axial(mass: float, major: float, minor: float) -> tuple[float, float]:
    """(diametral, axial) moments of a solid torus about its centre (the study's 1.2.1)."""
    diametral = mass * (5.0 / 8.0 * minor**2 + 0.5 * major**2)
    axial = mass * (3.0 / 4.0 * minor**2 + major**2)
    return diametral, axial


def derive(measured: dict[str, float]) -> dict[str, Any]:
    """The study's section 1.1: masses from densities, inertia tensors from the parts.

    Arguments:
        measured: Table 1 values keyed as in ``[measured]`` (grams and millimetres).

    Returns:
        ``m_frame_kg``, ``m_rotor_kg``, ``I_frame_kgm2``, ``I_rotor_kgm2`` (lists of three),
        ``L_m`` (= h_rod / 2) and ``g_mps2``, plus the parts' masses under ``parts_kg``.
    """
    mm = 1e-3
    r_rot = measured["r_rot_mm"] * mm
    h_rod = measured["h_rod_mm"] * mm
    H_rot = measured["H_rot_mm"] * mm
    R_rotor, r_rotor = measured["R_maj_rotor_mm"] * mm, measured["R_min_rotor_mm"] * mm
    R_V, r_V = measured["R_maj_v_tor_mm"] * mm, measured["R_min_v_tor_mm"] * mm
    R_H, r_H = measured["R_maj_H_tor_mm"] * mm, measured["R_min_H_tor_mm"] * mm

    # Rotor: the measured mass includes its rod; the rod goes to the frame, the torus stays.
    v_rotor_torus = torus_volume(R_rotor, r_rotor)
    v_rotor_rod = math.pi * r_rot**2 * H_rot
    rotor_density = measured["m_rotor_g"] * 1e-3 / (v_rotor_torus + v_rotor_rod)
    m_rotor = rotor_density * v_rotor_torus
    m_frame = measured["m_frame_g"] * 1e-3 + rotor_density * v_rotor_rod

    # Frame: one density shared by the horizontal torus, the vertical torus and the rod.
    v_H = torus_volume(R_H, r_H)
    v_V = torus_volume(R_V, r_V)
    v_rod = math.pi * r_rot**2 * h_rod
    frame_density = m_frame / (v_H + v_V + v_rod)
    m_H, m_V, m_rod = (frame_density * v for v in (v_H, v_V, v_rod))

    dia_H, ax_H = torus_inertia_axial(m_H, R_H, r_H)  # axis along z3
    dia_V, ax_V = torus_inertia_axial(m_V, R_V, r_V)  # axis along y3 (the ring stands in x3-z3)
    rod_dia = m_rod * (3 * r_rot**2 + h_rod**2) / 12.0
    rod_ax = m_rod * r_rot**2 / 2.0
    I_frame = [dia_H + dia_V + rod_dia, dia_H + ax_V + rod_dia, ax_H + dia_V + rod_ax]
    dia_R, ax_R = torus_inertia_axial(m_rotor, R_rotor, r_rotor)
    return {
        "m_frame_kg": m_frame,
        "m_rotor_kg": m_rotor,
        "I_frame_kgm2": I_frame,
        "I_rotor_kgm2": [dia_R, dia_R, ax_R],
        "L_m": h_rod / 2.0,
        "g_mps2": STANDARD_GRAVITY,
        "parts_kg": {"horizontal_torus": m_H, "vertical_torus": m_V, "rod": m_rod},
    }


def _number(table: str, key: str, value: Any, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(f"{source}: [{table}] {key} = {value!r} is not a number")
    if not math.isfinite(value):
        raise ParamsError(f"{source}: [{table}] {key} = {value!r} is not finite")
    return float(value)


def _check_keys(table: str, got: dict, allowed: tuple[str, ...], required: bool, source: str):
    unknown = [k for k in got if k not in allowed]
    if unknown:
        raise ParamsError(
            f"{source}: unknown key '{unknown[0]}' in [{table}] (known keys: {', '.join(allowed)})"
        )
    if required:
        missing = [k for k in allowed if k not in got]
        if missing:
            raise ParamsError(f"{source}: [{table}] is missing key '{missing[0]}'")


def _inertia(table: str, key: str, value: Any, source: str) -> list[float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ParamsError(f"{source}: [{table}] {key} must be a list of three numbers [xx, yy, zz]")
    moments = [_number(table, key, v, source) for v in value]
    check_inertia(moments, f"{source}: [{table}] {key}")
    return moments


def check_inertia(moments, where: str) -> None:
    """Principal moments must be positive and obey the triangle inequality (I_a <= I_b + I_c)."""
    a, b, c = (float(m) for m in moments)
    if min(a, b, c) <= 0:
        raise ParamsError(f"{where} = {[a, b, c]} has a moment <= 0")
    # A small relative slack: thin rings sit on the bound (I_axial = 2 I_diametral) exactly.
    slack = 1e-9 * (a + b + c)
    for name, big, s1, s2 in (("xx", a, b, c), ("yy", b, a, c), ("zz", c, a, b)):
        if big > s1 + s2 + slack:
            raise ParamsError(
                f"{where} = {[a, b, c]} violates the triangle inequality: {name} exceeds the sum "
                "of the other two, which no rigid body can"
            )


# What a toy gyroscope's numbers can plausibly be, by the unit in a key's name: (what, unit, in
# SI, low, high). A value outside is possible, but most likely a slip of units (metres typed in
# a millimetre key), and gets a warning that says which.
_PLAUSIBLE = {
    "mm": ("length", "mm", 1e-3, 1.0, 1000.0),
    "m": ("length", "m", 1.0, 1e-3, 1.0),
    "g": ("mass", "g", 1e-3, 1.0, 10_000.0),
    "kg": ("mass", "kg", 1.0, 1e-3, 10.0),
}


def plausibility_warnings(table: str, values: dict[str, float], source: str) -> list[str]:
    """The warnings a toy gyroscope's ``[table]`` ``values`` earn (see :data:`_PLAUSIBLE`): a
    length under 1 mm or over 1 m, a mass under 1 g or over 10 kg, each with the likely slip,
    and a rotor lighter than a tenth of its frame."""
    found = []
    for key, value in values.items():
        kind = _PLAUSIBLE.get(key.rpartition("_")[2])
        if kind is None or isinstance(value, list):
            continue
        what, unit, _, low, high = kind
        if value < low:
            slip = f"{value * 1000:g} {unit}"
        elif value > high:
            slip = f"{value / 1000:g} {unit}"
        else:
            continue
        found.append(
            f"{source}: [{table}] {key} = {value:g} {unit} is an unlikely {what} for a toy "
            f"gyroscope ({low:g}-{high:g} {unit}): did you mean {slip}?"
        )
    rotor, frame = (
        values.get("m_rotor_g", values.get("m_rotor_kg")),
        values.get("m_frame_g", values.get("m_frame_kg")),
    )
    if rotor is not None and frame is not None and rotor < 0.1 * frame:
        found.append(
            f"{source}: [{table}] the rotor ({rotor:g}) is lighter than a tenth of the frame "
            f"({frame:g}); a gyroscope's rotor carries most of its mass: check the units"
        )
    return found


def params_from_dict(doc: dict[str, Any], source: str = "parameters") -> GyroParams:
    """Build parameters from a parsed TOML document (tables ``measured``, ``derived``,
    ``dissipation``).

    Arguments:
        doc: the parsed file.
        source: the file's name, for error messages.

    Returns:
        A :class:`GyroParams` in SI units.

    Raises:
        ParamsError: a missing, unknown, non-numeric or non-physical value (the message names the
            key).

    Warns:
        ParamsWarning: a value a toy gyroscope is unlikely to have, with the likely slip of
            units (:func:`plausibility_warnings`).
    """
    tables = {"measured", "derived", "dissipation", "name", "description"}
    for key in doc:
        if key not in tables:
            raise ParamsError(
                f"{source}: unknown table or key '{key}' (expected [measured], optional [derived], "
                "[dissipation])"
            )
    if "measured" not in doc or not isinstance(doc["measured"], dict):
        raise ParamsError(f"{source}: the [measured] table is missing")
    raw = doc["measured"]
    _check_keys("measured", raw, MEASURED_KEYS, True, source)
    measured = {k: _number("measured", k, raw[k], source) for k in MEASURED_KEYS}
    for key, value in measured.items():
        if value <= 0:
            raise ParamsError(f"{source}: [measured] {key} = {value} must be positive")
    for major, minor in (
        ("R_maj_rotor_mm", "R_min_rotor_mm"),
        ("R_maj_v_tor_mm", "R_min_v_tor_mm"),
        ("R_maj_H_tor_mm", "R_min_H_tor_mm"),
    ):
        if measured[minor] >= measured[major]:
            raise ParamsError(
                f"{source}: [measured] {minor} = {measured[minor]} must be smaller than "
                f"{major} = {measured[major]} (a ring torus)"
            )
    slips = plausibility_warnings("measured", measured, source)
    values = derive(measured)
    check_inertia(values["I_frame_kgm2"], f"{source}: derived I_frame_kgm2")

    overrides = doc.get("derived", {})
    if not isinstance(overrides, dict):
        raise ParamsError(f"{source}: [derived] must be a table")
    _check_keys("derived", overrides, DERIVED_KEYS, False, source)
    for key, value in overrides.items():
        if key.startswith("I_"):
            values[key] = _inertia("derived", key, value, source)
            continue
        number = _number("derived", key, value, source)
        if _BY_KEY[key].lower_open and number <= _BY_KEY[key].lower:
            raise ParamsError(f"{source}: [derived] {key} = {number} must be positive")
        if number < _BY_KEY[key].lower:
            raise ParamsError(f"{source}: [derived] {key} = {number} must be >= 0")
        values[key] = number
    slips += plausibility_warnings("derived", {k: values[k] for k in overrides}, source)
    for slip in slips:
        warnings.warn(slip, ParamsWarning, stacklevel=2)

    dissipation = doc.get("dissipation", {})
    if not isinstance(dissipation, dict):
        raise ParamsError(f"{source}: [dissipation] must be a table")
    _check_keys("dissipation", dissipation, DISSIPATION_KEYS, False, source)
    damping = {}
    for key in DISSIPATION_KEYS:
        number = _number("dissipation", key, dissipation.get(key, 0.0), source)
        if number < 0:
            raise ParamsError(f"{source}: [dissipation] {key} = {number} must be >= 0")
        damping[key] = number

    f64 = float64
    mm = 1e-3
    geometry = Geometry(
        r_rot=f64(measured["r_rot_mm"] * mm),
        R_maj_rotor=f64(measured["R_maj_rotor_mm"] * mm),
        R_min_rotor=f64(measured["R_min_rotor_mm"] * mm),
        h_rod=f64(measured["h_rod_mm"] * mm),
        H_rot=f64(measured["H_rot_mm"] * mm),
        R_sph=f64(measured["R_sph_mm"] * mm),
        R_maj_v_tor=f64(measured["R_maj_v_tor_mm"] * mm),
        R_maj_H_tor=f64(measured["R_maj_H_tor_mm"] * mm),
        R_min_v_tor=f64(measured["R_min_v_tor_mm"] * mm),
        R_min_H_tor=f64(measured["R_min_H_tor_mm"] * mm),
    )
    return GyroParams(
        m_frame=f64(values["m_frame_kg"]),
        m_rotor=f64(values["m_rotor_kg"]),
        I_frame=f64(values["I_frame_kgm2"]),
        I_rotor=f64(values["I_rotor_kgm2"]),
        L=f64(values["L_m"]),
        g=f64(values["g_mps2"]),
        bearing_damping=f64(damping["bearing_damping_Nms"]),
        pivot_damping=f64(damping["pivot_damping_Nms"]),
        geometry=geometry,
    )


def load_params(path: str | pathlib.Path | None = None) -> GyroParams:
    """Load a gyroscope parameters file (TOML; see ``data/gyroscope.toml`` for the format).

    Arguments:
        path: the file; ``None`` loads the study's toy (``data/gyroscope.toml``).

    Returns:
        A :class:`GyroParams` pytree in SI units.

    Raises:
        ParamsError: unreadable file, bad TOML, or a bad value (the message names the key).
    """
    path = data_path("gyroscope.toml") if path is None else pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ParamsError(f"cannot read parameters file {str(path)!r}: {err.strerror}") from None
    except UnicodeDecodeError:
        raise ParamsError(f"parameters file {str(path)!r} is not UTF-8 text") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ParamsError(f"parameters file {str(path)!r} is not valid TOML: {err}") from None
    return params_from_dict(doc, source=path.name)
