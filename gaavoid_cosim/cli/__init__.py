"""The ``gaavoid`` command line: every argparse parser lives in this package."""

from gaavoid_cosim.cli.main import main

__all__ = ["main"]
