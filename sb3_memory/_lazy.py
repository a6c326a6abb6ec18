"""Lazy public names of a package (PEP 562): a name's module is imported on its first use.

So that ``import sb3_memory.memory`` does not load the envs, the tasks and the wrappers because the
package ``__init__`` names them all.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from typing import Any


def lazy_exports(package: str, exports: dict[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module-level ``__getattr__`` and ``__dir__`` of ``package`` for its lazy names.

    :param package: the package's ``__name__``.
    :param exports: public name -> the module that defines it; a name equal to the last part of its
        module (``"envs": "sb3_memory.envs"``) is that module itself.
    :return: ``(__getattr__, __dir__)``; assign both in the package ``__init__``. ``dir()`` then
        lists the lazy names beside what the package holds already.
    """

    def __getattr__(name: str) -> Any:
        module_name = exports.get(name)
        if module_name is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(module_name)
        value = module if module_name.rpartition(".")[2] == name else getattr(module, name)
        setattr(sys.modules[package], name, value)  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *exports})

    return __getattr__, __dir__
