"""``ros2idl`` schemas, as rosbag2 writes them for types defined in IDL (ROS 2 Jazzy and later).

The schema holds the type's IDL, then each dependency's, after a line of 80 ``=`` and a line
``IDL: pkg/msg/Name``. rosbags parses IDL; its parser takes no preprocessor lines, and the
``#include`` lines add nothing here (every included type is a block of its own).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from otas_logs.errors import SchemaError, one_line
from otas_logs.ros.msgdef import SEPARATOR

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["ros2idl_store_from_schema"]

_PREPROCESSOR = re.compile(r"^[ \t]*#.*$", re.MULTILINE)
_BLOCK_HEAD = re.compile(r"\A(?:IDL|MSG): *\S+[ \t]*\n")


def ros2idl_store_from_schema(schema_name: str, text: str) -> tuple[Typestore, str]:
    """A type store holding a ``ros2idl`` schema's definitions, and the type's ``pkg/msg/Name``."""
    from rosbags.typesys import Stores, get_types_from_idl, get_typestore  # noqa: PLC0415

    store = get_typestore(Stores.EMPTY)
    name = schema_name if "/msg/" in schema_name else schema_name.replace("/", "/msg/", 1)
    types = {}
    for block in re.split(rf"^{SEPARATOR}[ \t]*$\n?", text, flags=re.MULTILINE):
        body = _PREPROCESSOR.sub("", _BLOCK_HEAD.sub("", block.lstrip("\n")))
        if not body.strip():
            continue
        try:
            types.update(get_types_from_idl(body))
        except Exception as err:  # rosbags raises TypesysError and parser errors
            raise SchemaError(f"ros2idl schema {schema_name!r} does not parse ({one_line(err)})") from err
    if name not in types:
        raise SchemaError(f"ros2idl schema {schema_name!r} does not define {name!r}")
    store.register(types)
    return store, name
