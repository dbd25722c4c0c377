"""Exceptions gyrofit raises. Each carries one line a person can act on."""


class GyrofitError(Exception):
    """Base class: bad input or a failed computation, with a one-line message."""


class ParamsError(GyrofitError, ValueError):
    """A parameters file or value is wrong (names the key)."""


class InputError(GyrofitError, ValueError):
    """A command-line or API argument is wrong (names the value)."""


class SimulationError(GyrofitError, RuntimeError):
    """The ODE solver failed (names the time it reached and why)."""


class FitError(GyrofitError, RuntimeError):
    """A fit that cannot start: the data and the model given do not match (names by how much)."""


class ParamsWarning(UserWarning):
    """A parameter value that is possible but unlikely for a toy gyroscope (likely a slip of
    units); the message names the key, the value and the likely slip."""
