"""Object storage beside local paths: URLs, range reads, staging, uploads (fsspec underneath)."""

from __future__ import annotations

from otas_logs._lazy import lazy_package

# each module and the names it exports, imported when a name is first used
__all__, __getattr__, __dir__ = lazy_package(
    __name__,
    {
        "urls": ("Location", "ObjectUrl", "as_location", "is_url"),
        "objects": ("open_bytes",),
        "ranged": ("RangedObject", "TOTALS"),
        "staging": ("release_staged",),
    },
)
