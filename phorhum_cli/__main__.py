"""python -m phorhum_cli -> the phorhum command."""
from phorhum_cli.cli.app import run

run()
