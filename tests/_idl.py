"""MCAP files whose schemas are ``ros2idl``, as rosbag2 on ROS 2 Jazzy writes types defined in IDL.

The IDL is generated here from rosbags' type definitions the way ``rosidl_adapter`` writes it
(nested modules, ``#include`` lines, ``sequence<>`` and fixed arrays), one block per type with
rosbag2's ``IDL: pkg/msg/Name`` separators.
"""

from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.typesys import Stores, get_typestore

_IDL_BASE = {"float64": "double", "float32": "float", "bool": "boolean", "byte": "octet", "char": "uint8"}


def _type(node: tuple) -> tuple[str, str]:
    """(IDL type, array suffix) of a rosbags field node."""
    kind, detail = node
    if kind.name == "BASE":
        return _IDL_BASE.get(detail[0], detail[0]), ""
    if kind.name == "NAME":
        return detail.replace("/", "::"), ""
    inner, size = detail
    inner_type, _ = _type(inner)
    return (f"sequence<{inner_type}>", "") if kind.name == "SEQUENCE" else (inner_type, f"[{size}]")


def _dependencies(store, name: str, seen: list[str]) -> list[str]:
    if name in seen:
        return seen
    seen.append(name)
    for _, (kind, detail) in store.fielddefs[name][1]:
        nested = (
            detail if kind.name == "NAME" else detail[0][1] if kind.name in ("ARRAY", "SEQUENCE") else None
        )
        if isinstance(nested, str):
            _dependencies(store, nested, seen)
    return seen


def _block(store, name: str) -> str:
    package, _, short = name.split("/")
    fields = store.fielddefs[name][1]
    includes = sorted({f'#include "{d[1]}.idl"' for _, d in fields if d[0].name == "NAME"})
    lines = [f"// generated from rosidl_adapter/resource/msg.idl.em\n// with input from {name}.msg\n"]
    lines += [*includes, "", f"module {package} {{", "  module msg {", f"    struct {short} {{"]
    for field, node in fields:
        kind, suffix = _type(node)
        lines.append(f"      {kind} {field}{suffix};\n")
    lines += ["    };", "  };", "};", ""]
    return "\n".join(lines)


def idl_schema(name: str) -> str:
    store = get_typestore(Stores.ROS2_JAZZY)
    names = _dependencies(store, name, [])
    parts = [_block(store, names[0])]
    for dep in names[1:]:
        parts.append(f"{'=' * 80}\nIDL: {dep}\n{_block(store, dep)}")
    return "\n".join(parts)


def with_idl_schemas(source: Path, out: Path) -> Path:
    """A copy of an MCAP file with every ``ros2msg`` schema rewritten as ``ros2idl``."""
    with open(source, "rb") as a, open(out, "wb") as b:
        reader, writer = make_reader(a), Writer(b)
        writer.start("ros2", "test")
        ids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.id not in ids:
                schema_id = writer.register_schema(schema.name, "ros2idl", idl_schema(schema.name).encode())
                ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schema_id)
            writer.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    return out
