"""``UsageError`` and the one-line argument parser every ``lgas`` command uses."""

from __future__ import annotations

import argparse


class UsageError(Exception):
    """A user mistake: printed as one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one ``UsageError`` line instead of usage + message."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message} (see --help)")
