from gyrofit.cli import run_command

run_command()
