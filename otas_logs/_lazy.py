"""Lazy exports for ``otas_logs`` and its subpackages: a name's module is imported on first use.

Each package lists its public names and their modules; importing the package imports none of them,
so ``import otas_logs`` and the light subpackages load no model library.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any

__all__ = ["lazy_exports", "lazy_package"]


def lazy_exports(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package``, whose names are ``exports``.

    Args:
        package: The package's ``__name__``.
        exports: Each public name and the module that defines it.

    Returns:
        The two module functions (PEP 562).
    """

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(module), name)
        setattr(sys.modules[package], name, value)  # later lookups skip this function
        return value

    def __dir__() -> list[str]:
        return sorted(exports)

    return __getattr__, __dir__


def lazy_package(
    package: str, modules: Mapping[str, tuple[str, ...]]
) -> tuple[list[str], Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__all__``, ``__getattr__`` and ``__dir__`` of a subpackage that exports lazily.

    Args:
        package: The package's ``__name__``.
        modules: Each module (relative to ``package``) and the public names it defines.

    Returns:
        The package's public names and its two module functions.
    """
    exports = {name: f"{package}.{module}" for module, names in modules.items() for name in names}
    return sorted(exports), *lazy_exports(package, exports)
