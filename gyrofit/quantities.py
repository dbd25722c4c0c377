"""Every quantity gyrofit takes or reports by name, with its unit: the study's state, the release
time, the toy's parameters, and the camera's and the clock's unknowns in a fit.

One table serves every place a quantity is named: the fit (``fit_names``, ``--fit``, ``--fix``,
``fit.json``), a sweep's axes (``--x``, ``--y``), a parameter file's ``[derived]`` and
``[dissipation]`` keys, and the printouts. Values are SI (angles in radians); a parameter's
*key* carries its unit (``L_m``, ``I_frame_xx_kgm2``), as parameter files and sweep axes spell
it, while the fit names it bare (``L``). Plain Python: importing this module loads no JAX.

    >>> from gyrofit.quantities import QUANTITIES
    >>> QUANTITIES["L"].unit, QUANTITIES["L"].key
    ('m', 'L_m')
"""

from __future__ import annotations

import dataclasses
import math

from ._errors import InputError


@dataclasses.dataclass(frozen=True)
class Quantity:
    """A named quantity.

    Attributes:
        name: its name in the fit, ``--fix`` and ``fit.json`` (``beta``, ``L``,
            ``bearing_damping``).
        unit: its SI unit as printed (``rad``, ``rad/s``, ``m``, ``kg m^2``, ``N m s``; ``""``
            for a pure number).
        kind: ``state`` (an entry of the study's state X), ``time`` (the release before the
            first frame), ``parameter`` (a field of :class:`gyrofit.GyroParams`) or
            ``nuisance`` (a fit's unknown of the camera or the clock).
        suffix: the unit as a parameter's key spells it (``kgm2``); ``""``: the key is the name.
        field: the :class:`gyrofit.GyroParams` field a parameter sets (``I_frame``).
        index: the entry of that field's 3-vector, or None for a scalar field.
        lower: the smallest value a parameter may take (None: any), and whether that value is
            itself excluded (``lower_open``).
        spec_unit, spec_factor: the unit a sweep axis is written in, and its size in SI
            (degrees for angles: ``spec_factor = pi / 180``).
    """

    name: str
    unit: str
    kind: str
    suffix: str = ""
    field: str | None = None
    index: int | None = None
    lower: float | None = None
    lower_open: bool = False
    spec_unit: str | None = None
    spec_factor: float = 1.0

    @property
    def key(self) -> str:
        """Its name as parameter files and sweep axes spell it, the unit in it (``L_m``)."""
        return f"{self.name}_{self.suffix}" if self.suffix else self.name

    @property
    def file_key(self) -> str:
        """The parameter file's key of its field (``I_frame_kgm2`` for the 3-vector's entries)."""
        return f"{self.field}_{self.suffix}" if self.field else self.key

    @property
    def axis_unit(self) -> str:
        """The unit a sweep axis of it is written in."""
        return self.unit if self.spec_unit is None else self.spec_unit


_DEGREE = math.pi / 180.0


def _table() -> dict[str, Quantity]:
    quantities = []
    for name in ("alpha", "beta", "gamma", "delta"):
        quantities.append(Quantity(name, "rad", "state", spec_unit="deg", spec_factor=_DEGREE))
    for name in ("alpha_dot", "beta_dot", "gamma_dot", "delta_dot"):
        quantities.append(Quantity(name, "rad/s", "state"))
    quantities.append(Quantity("t_offset", "s", "time"))
    positive = dict(kind="parameter", lower=0.0, lower_open=True)
    quantities += [
        Quantity("L", "m", suffix="m", field="L", **positive),
        Quantity("m_frame", "kg", suffix="kg", field="m_frame", **positive),
        Quantity("m_rotor", "kg", suffix="kg", field="m_rotor", **positive),
    ]
    for body in ("frame", "rotor"):
        for index, axis in enumerate(("xx", "yy", "zz")):
            quantities.append(
                Quantity(f"I_{body}_{axis}", "kg m^2", suffix="kgm2", field=f"I_{body}",
                         index=index, **positive)
            )  # fmt: skip
    nonnegative = dict(kind="parameter", lower=0.0)
    quantities += [
        Quantity("g", "m/s^2", suffix="mps2", field="g", **nonnegative),
        Quantity("bearing_damping", "N m s", suffix="Nms", field="bearing_damping", **nonnegative),
        Quantity("pivot_damping", "N m s", suffix="Nms", field="pivot_damping", **nonnegative),
    ]
    # A pixel-space fit's camera unknowns, about its start: the focal length's logarithm, the
    # world's tilt about x0 and y0 (its turn about z0 only offsets alpha), O's offset in camera
    # coordinates; and the frames' times against the release.
    quantities += [
        Quantity("camera_log_focal", "", "nuisance"),
        Quantity("camera_tilt_x", "rad", "nuisance"),
        Quantity("camera_tilt_y", "rad", "nuisance"),
        Quantity("camera_x", "m", "nuisance"),
        Quantity("camera_y", "m", "nuisance"),
        Quantity("camera_z", "m", "nuisance"),
        Quantity("time_shift", "s", "nuisance"),
    ]
    # A camera that moved while it filmed: the table's height below the pivot, which scales its
    # path's translations (the toy's parallax against the table).
    quantities.append(Quantity("table_height", "m", "nuisance"))
    return {q.name: q for q in quantities}


QUANTITIES: dict[str, Quantity] = _table()
UNITS = {name: q.unit for name, q in QUANTITIES.items()}  # name -> SI unit, as printed
STATE_NAMES = tuple(n for n, q in QUANTITIES.items() if q.kind == "state")
# the state's four angles (alpha, beta, gamma, delta): printed and swept in degrees
STATE_ANGLE_NAMES = tuple(n for n in STATE_NAMES if QUANTITIES[n].spec_unit == "deg")
# The camera's unknowns, in the order gyrofit.camera.moved_camera takes them, and the frames'
# times against the release.
CAMERA_NAMES = tuple(n for n in QUANTITIES if n.startswith("camera_"))
TIME_SHIFT = "time_shift"
TABLE_HEIGHT = "table_height"
# The parameters a fit can adjust (GyroParams fields of those names): the lever arm, and the
# two dampings; the masses and moments are measured, not fitted.
FITTED_PARAMETER_NAMES = ("L", "bearing_damping", "pivot_damping")
FITTABLE = STATE_NAMES + ("t_offset",) + FITTED_PARAMETER_NAMES
FRICTION_NAMES = ("bearing_damping", "pivot_damping")
# A sweep's axes: the state's entries by name, the parameters by key (``L_m``).
PARAMETER_AXES = {q.key: q for q in QUANTITIES.values() if q.kind == "parameter"}
AXIS_NAMES = STATE_NAMES + tuple(PARAMETER_AXES)


def quantity(name: str) -> Quantity:
    """The quantity ``name`` (a bare name, or a parameter's key such as ``L_m``).

    Raises:
        KeyError: no quantity of that name.
    """
    found = QUANTITIES.get(name) or PARAMETER_AXES.get(name)
    if found is None:
        raise KeyError(name)
    return found


def unit_of(name: str) -> str:
    """The SI unit of the quantity ``name``, as printed."""
    return quantity(name).unit


def parse_fixed_item(item: str) -> tuple[str, float]:
    """``NAME=VALUE`` (SI; angles in radians) with NAME a fittable quantity.

    Raises:
        InputError: not of that form, an unknown name, a value that is not a finite number.
    """
    name, sep, value = str(item).partition("=")
    name = name.strip()
    if not sep or name not in FITTABLE:
        raise InputError(
            f"--fix {item!r}: expected NAME=VALUE with NAME one of {', '.join(FITTABLE)}"
        )
    try:
        number = float(value)
    except ValueError:
        raise InputError(f"--fix {item!r}: {value!r} is not a number") from None
    if not math.isfinite(number):
        raise InputError(f"--fix {item!r}: value is not finite")
    return name, number


def split_axis_spec(spec: str) -> tuple[str, float, float, int]:
    """``NAME:START:STOP:N`` (e.g. ``delta_dot:100:600:64``) as ``(name, start, stop, n)``.

    Raises:
        InputError: a malformed spec, an unknown name, a bad number.
    """
    parts = [p.strip() for p in str(spec).split(":")]
    if len(parts) != 4 or not parts[0]:
        raise InputError(
            f"axis spec {spec!r} must be NAME:START:STOP:N "
            "(e.g. delta_dot:100:600:64 or beta:0:30:32)"
        )
    name, start_text, stop_text, n_text = parts
    if name not in AXIS_NAMES:
        raise InputError(
            f"unknown sweep variable {name!r} in {spec!r} (choose from: {', '.join(AXIS_NAMES)})"
        )
    bounds = []
    for what, text in (("START", start_text), ("STOP", stop_text)):
        try:
            bounds.append(float(text))
        except ValueError:
            raise InputError(f"axis spec {spec!r}: {what} = {text!r} is not a number") from None
    try:
        n = int(n_text)
    except ValueError:
        raise InputError(f"axis spec {spec!r}: N = {n_text!r} is not an integer") from None
    return name, bounds[0], bounds[1], n


def check_quantity(name: str, what: str = "fit") -> str:
    """``name`` if it is a fittable quantity, else an InputError listing them."""
    if name not in FITTABLE:
        raise InputError(f"cannot {what} {name!r}: choose from {', '.join(FITTABLE)}")
    return name


def parse_fit_names(names) -> tuple[str, ...]:
    """Validate the quantities to fit (a sequence, or a string like ``"beta,gamma_dot"``).

    Raises:
        InputError: none, an unknown name (the message lists the known ones), or one twice.
    """
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    names = tuple(names)
    if not names:
        raise InputError("--fit needs at least one name")
    for name in names:
        check_quantity(name)
    if len(set(names)) != len(names):
        raise InputError(f"--fit names a quantity twice: {','.join(names)}")
    return names
