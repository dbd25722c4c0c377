"""``python -m gyrofit``: the ``gyrofit`` command, with its settings (its programs kept)."""

from gyrofit import _command_settings

_command_settings()  # (the console script's name sets them as gyrofit is imported; -m's cannot)

from gyrofit.cli import run_command  # noqa: E402  (after the settings)

run_command()
