"""Lazy re-exports for a package's `__init__` (PEP 562): a name's module loads on first use.

`import multires_q` then costs nothing but this table, and a process that needs one corner of
the package (a panel worker, `multires_q.envs`) imports only that corner. Tools do not run
`__getattr__`: the `__init__` names the same imports under `if TYPE_CHECKING:` (the
scientific-Python lazy_loader pattern, SPEC 1), and installs the lazy pair only at run time.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(package: str, table: dict[str, str]) -> tuple[Callable, Callable]:
    """(`__getattr__`, `__dir__`) for `package`, exporting each name from its module in `table`.

    Args:
      package: the package's `__name__`.
      table: {public name: module path relative to the package, e.g. "aero.panel"}.
    """

    def __getattr__(name: str):
        try:
            module = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        return getattr(importlib.import_module(f"{package}.{module}"), name)

    def __dir__() -> list[str]:
        return sorted(table)

    return __getattr__, __dir__
