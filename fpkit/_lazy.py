"""Names of a package imported on first use (PEP 562), so that importing the package, or one
light module of it, does not load every module's libraries."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable


def lazy_names(package: str, namespace: dict, names: dict[str, str | tuple[str, str | None]],
               submodules: Iterable[str] = (), public: Iterable[str] = ()
               ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of ``package`` (its ``namespace``:
    ``globals()``): ``names`` maps a public name to its module (the attribute of the same
    name) or to ``(module, attribute)`` (attribute None: the module itself); ``submodules``
    are imported by name. A name is looked up once, then kept in ``namespace``."""
    subs = set(submodules)
    listed = set(names) | subs | set(public)

    def __getattr__(name: str):
        if name in names:
            where = names[name]
            module, attr = (where, name) if isinstance(where, str) else where
            mod = importlib.import_module(module)
            value = mod if attr is None else getattr(mod, attr)
        elif name in subs:
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        namespace[name] = value   # later look-ups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | listed)

    return __getattr__, __dir__
