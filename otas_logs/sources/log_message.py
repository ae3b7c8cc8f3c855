"""One message of a log as the readers hand it on: its topic, type, log time, raw bytes and the
decoder of its channel (a leaf: the MCAP and rosbags readers and the message stream all use it)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from otas_logs.errors import SchemaError, one_line

__all__ = ["LogMessage"]


@dataclass(frozen=True)
class LogMessage:
    topic: str
    type_name: str
    log_time_ns: int
    data: bytes
    decode: Callable[[bytes], Any]

    def decoded(self) -> Any:
        """The decoded message, decoded once (several cameras read the same TF message)."""
        cached = self.__dict__.get("_decoded")
        if cached is not None:
            return cached
        try:
            value = self.decode(self.data)
        except Exception as err:  # decoders raise their own types on malformed data
            raise SchemaError(
                f"{self.topic}: cannot decode {self.type_name} message ({one_line(err)})"
            ) from err
        self.__dict__["_decoded"] = value  # frozen: the cache is not a field
        return value
