"""A package's interface named in its `__init__` without importing it all at once: a command that needs
one file format does not pay for the readers' OpenCV and open3d (PEP 562's module __getattr__)."""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(package: str, exports: dict[str, str]) -> Callable[[str], object]:
    """The `__getattr__` of `package`: each name in `exports` is taken from its module (relative to the
    package) when first asked for."""

    def __getattr__(name: str) -> object:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{exports[name]}"), name)

    return __getattr__
