"""Benchmarks behind ``otas-logs bench``: targets are measured here, never in timed tests."""

from __future__ import annotations

__all__: list[str] = []
