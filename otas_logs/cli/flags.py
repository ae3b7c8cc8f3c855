"""The library's words for settings, as the command line's flags.

The library names a setting by its argument or field name between backticks, with its value after
it or inside (```stride``` 0, ```camera='all'```); every message the CLI prints (errors, warnings,
reports) shows it as the flag that sets it (``--stride 0``, ``--camera all``). A name no flag sets
stays as it is.
"""

from __future__ import annotations

import ast
import re

from otas_logs.errors import OtasError, UsageError

__all__ = ["FIELD_FLAGS", "as_flags", "exit_code"]

# library argument or field -> the flag that sets it
FIELD_FLAGS: dict[str, str] = {
    # ReaderOptions (frames/options.py)
    "camera": "--camera",
    "rgb_topic": "--rgb",
    "rgb_topics": "--rgb",
    "depth_topic": "--depth",
    "camera_info_topic": "--camera-info",
    "pose_topic": "--pose-topic",
    "pose_child_frame": "--pose-child-frame",
    "world_frame": "--world-frame",
    "camera_frame": "--camera-frame",
    "with_pose": "--no-pose",
    "slop_ms": "--slop-ms",
    "max_depth_m": "--max-depth-m",
    "undistort": "--undistort",
    "clock": "--clock",
    "start_s": "--start",
    "end_s": "--end",
    "stride": "--stride",
    "max_frames": "--max-frames",
    "min_translation_m": "--min-translation-m",
    "min_rotation_deg": "--min-rotation-deg",
    "tf_tolerance_ms": "--tf-tolerance-ms",
    # LiDAR scans
    "lidar_topics": "--lidar",
    "lidar": "--lidar",
    "lidar_map": "--lidar-map",
    "max_gap_ms": "--lidar-max-gap-ms",
    # models, prompts (jobs/setup.py, models/)
    "preset": "--preset",
    "overrides": "--set",
    "refine": "--no-refine",
    "weights": "--weights",
    "device": "--device",
    "positive": "--prompt",
    "negative": "--negative",
    "classes": "--classes",
    # outputs, jobs
    "overwrite": "--overwrite",
    "passthrough": "--no-passthrough",
    "rrd": "--rrd",
    "workers": "--workers",
    "use_ray": "--ray",
    "ray_address": "--ray-address",
    "formats": "--format",
    "batch_size": "--batch-size",
    "frames": "--frames",
    "dataset": "-o",
    "port": "--port",
    "cameras": "--cameras",
    # evaluation
    "gt_topics": "--gt-topic",
    "ontology": "--ontology",
    "class_map": "--class-map",
    # preset fields with a flag of their own (map)
    "spatial.window": "--window",
    "spatial.voxel_size_m": "--voxel-m",
}

# settings whose flag switches a default off: named with that value, the flag alone
_SWITCHED_OFF = {"with_pose", "refine", "passthrough"}
_MARK = re.compile(r"`([a-z][a-z0-9_.]*)(?:=([^`]*))?`")


def as_flags(text: str) -> str:
    """``text`` with each setting the library names (```name``` or ```name=value```) as its flag."""
    return _MARK.sub(_flag, text)


def exit_code(err: OtasError) -> int:
    """2 for a usage error (the arguments cannot work), 1 for the others."""
    return 2 if isinstance(err, UsageError) else 1


def _flag(match: re.Match[str]) -> str:
    name, value = match.group(1), match.group(2)
    flag = FIELD_FLAGS.get(name)
    if flag is None:
        return match.group(0)
    if value is None or name in _SWITCHED_OFF:
        return flag
    return f"{flag} {_plain(value)}"


def _plain(value: str) -> str:
    """A value as typed on the command line: a quoted text without its quotes."""
    try:
        parsed = ast.literal_eval(value)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return value
    return parsed if isinstance(parsed, str) else value
