"""Jobs: whole runs that connect sources, stages, formats and sinks (one image, one log, many logs).

The runs themselves are exported from ``otas_logs``; here: where ``label`` runs its logs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from otas_logs._lazy import lazy_exports

if TYPE_CHECKING:  # the names as the type checker sees them; imported on first use
    from otas_logs.jobs.features import read_rgb_image as read_rgb_image
    from otas_logs.jobs.label_backends import in_process as in_process
    from otas_logs.jobs.label_backends import ray_tasks as ray_tasks
    from otas_logs.jobs.label_backends import worker_processes as worker_processes

# name -> the module that defines it (imported when the name is first used: they load torch)
_EXPORTS = {
    "in_process": "otas_logs.jobs.label_backends",
    "ray_tasks": "otas_logs.jobs.label_backends",
    "worker_processes": "otas_logs.jobs.label_backends",
    "read_rgb_image": "otas_logs.jobs.features",
}
__all__ = ["in_process", "ray_tasks", "read_rgb_image", "worker_processes"]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
