"""Package attributes imported when first used, so that importing a package stays cheap (a query from a model
file imports neither pgmpy nor torch)."""

from __future__ import annotations

import importlib


def lazy_getattr(package: str, table: dict[str, str]):
    """A module ``__getattr__`` for ``package``: ``name`` comes from module ``table[name]`` on first use."""

    def __getattr__(name: str):
        if name in table:
            value = getattr(importlib.import_module(table[name]), name)
            setattr(importlib.import_module(package), name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
