"""Evaluation: datasets with ground truth (protocols), metrics, reports."""

from __future__ import annotations

from typing import TYPE_CHECKING

from otas_logs._lazy import lazy_exports

if TYPE_CHECKING:  # the names as the type checker sees them; imported on first use
    from otas_logs.eval.datasets import EvalProtocol as EvalProtocol
    from otas_logs.eval.datasets import log_classes as log_classes
    from otas_logs.eval.datasets import log_protocol as log_protocol
    from otas_logs.eval.datasets import orfd_protocol as orfd_protocol
    from otas_logs.eval.datasets import rellis_protocol as rellis_protocol
    from otas_logs.eval.report import EvalRun as EvalRun
    from otas_logs.eval.report import markdown_report as markdown_report

# name -> the module that defines it (imported when the name is first used: they load torch)
_EXPORTS = {
    "EvalProtocol": "otas_logs.eval.datasets",
    "orfd_protocol": "otas_logs.eval.datasets",
    "rellis_protocol": "otas_logs.eval.datasets",
    "log_protocol": "otas_logs.eval.datasets",
    "log_classes": "otas_logs.eval.datasets",
    "EvalRun": "otas_logs.eval.report",
    "markdown_report": "otas_logs.eval.report",
}
__all__ = [
    "EvalProtocol",
    "EvalRun",
    "log_classes",
    "log_protocol",
    "markdown_report",
    "orfd_protocol",
    "rellis_protocol",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
