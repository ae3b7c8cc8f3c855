"""The ``otas-logs`` command line (``otas_logs.cli:main``): one module per group of commands.

- ``app``: the command group, ``main`` (errors to one line and an exit code), ``info``, ``sample``,
  ``frames`` and ``bench``;
- ``models``, ``map``, ``label``, ``eval``: the commands that run models, the 3D commands,
  dataset jobs and evaluation;
- ``options``: options shared by commands.
"""

from __future__ import annotations

from otas_logs.cli.app import cli as cli
from otas_logs.cli.app import main as main

__all__ = ["cli", "main"]
