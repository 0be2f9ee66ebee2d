"""Every exception the project defines derives from one root, ``hal.errors.GripperdError``.

The walk imports every module of ``gripperd`` and ``hal`` and looks at the classes each one
defines itself; a new ``class XError(ValueError)`` anywhere fails here.  Control-flow
signals that are no errors (``StopRequested``) derive from ``BaseException`` only, like
``KeyboardInterrupt``, and are not ``Exception`` subclasses.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from types import ModuleType

import gripperd
import hal
from hal.errors import GripperdError


def _modules() -> list[ModuleType]:
    found = []
    for package in (gripperd, hal):
        found.append(package)
        prefix = package.__name__ + "."
        for info in pkgutil.walk_packages(package.__path__, prefix):
            if info.name.endswith(".__main__"):
                continue  # runs the command line when imported
            found.append(importlib.import_module(info.name))
    return found


def _own_exceptions(module: ModuleType) -> list[type[Exception]]:
    return [
        obj
        for _, obj in inspect.getmembers(module, inspect.isclass)
        if obj.__module__ == module.__name__ and issubclass(obj, Exception)
    ]


def test_the_walk_finds_the_projects_exceptions() -> None:
    names = {cls.__qualname__ for m in _modules() for cls in _own_exceptions(m)}
    # one of each kind: the root, a HAL error, a configuration error, a CLI error
    assert {"GripperdError", "HalFaultError", "ConfigError", "CtlError", "FrameError"} <= names


def test_every_exception_derives_from_the_one_root() -> None:
    outside = [
        f"{cls.__module__}.{cls.__qualname__}"
        for module in _modules()
        for cls in _own_exceptions(module)
        if not issubclass(cls, GripperdError)
    ]
    assert outside == []
