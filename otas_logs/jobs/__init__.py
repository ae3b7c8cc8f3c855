"""Jobs: whole runs that connect sources, stages, formats and sinks (one image, one log, many logs).

The runs themselves are exported from ``otas_logs``; here: where ``label`` runs its logs.
"""

from __future__ import annotations

from otas_logs._lazy import lazy_package

# each module and the names it exports, imported when a name is first used (these modules load torch)
__all__, __getattr__, __dir__ = lazy_package(
    __name__,
    {
        "label_backends": ("in_process", "ray_tasks", "worker_processes"),
    },
)
