"""``python -m otas_logs`` runs the CLI."""

from __future__ import annotations

from otas_logs.cli import main

raise SystemExit(main())
