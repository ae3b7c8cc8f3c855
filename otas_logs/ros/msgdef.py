"""ROS 2 message definitions concatenated the way rosbag2 stores them in MCAP schemas.

rosbag2 (``LocalMessageDefinitionSource``) writes the top-level ``.msg`` text, then every
dependency once, depth first, the dependencies of each definition in lexicographic order, each
preceded by a line of 80 ``=`` and ``MSG: pkg/Type``.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from otas_logs.errors import SchemaError
from otas_logs.ros.typestore import normalize_type_name, ros2_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["SEPARATOR", "rosbag2_message_definition", "split_message_definition"]

SEPARATOR = "=" * 80
_FIELD_TYPE = re.compile(r"^\s*([A-Za-z_][\w]*/(?:msg/)?[A-Za-z_]\w*)(?:\[[^\]]*\])?\s+\w", re.MULTILINE)


def split_message_definition(text: str) -> tuple[str, dict[str, str]]:
    """Split a concatenated definition into the top-level text and ``{"pkg/Type": text}``."""
    blocks = text.split(f"\n{SEPARATOR}\n")
    deps: dict[str, str] = {}
    for block in blocks[1:]:
        head, _, body = block.partition("\n")
        if not head.startswith("MSG: "):
            raise SchemaError(f"malformed message definition block {head!r}")
        deps[normalize_type_name(head[5:].strip())] = body.strip("\n") + "\n"
    return blocks[0].strip("\n") + "\n", deps


def rosbag2_message_definition(type_name: str, typestore: Typestore | None = None) -> str:
    """The full definition text of ``type_name`` for an MCAP schema, concatenated as rosbag2 does.

    Args:
        type_name: The ROS 2 type, e.g. ``sensor_msgs/msg/Image``.
        typestore: The type store to read it from (None: :func:`ros2_typestore`).

    Returns:
        The top-level definition, then each dependency once, depth first, after a separator line.

    Raises:
        SchemaError: The type is unknown to the store, or its generated definition is malformed.
    """
    store = typestore if typestore is not None else ros2_typestore()
    try:
        generated, _ = store.generate_msgdef(type_name, ros_version=2)
    except Exception as err:  # rosbags raises its own TypesysError subclasses, and KeyError
        raise SchemaError(f"unknown message type {type_name!r}") from err
    root, deps = split_message_definition(generated)
    parts = [root]
    seen: set[str] = set()

    def visit(text: str) -> None:
        for dep in sorted({normalize_type_name(m) for m in _FIELD_TYPE.findall(text)}):
            if dep in seen or dep not in deps:
                continue
            seen.add(dep)
            parts.append(f"\n{SEPARATOR}\nMSG: {dep}\n{deps[dep]}")
            visit(deps[dep])

    visit(root)
    return "".join(parts).rstrip("\n") + "\n"
