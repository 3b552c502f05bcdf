"""User controllers: ``--plugin MODULE`` and the ``lanenav.controllers`` entry-point group.

A plugin is a Python module that calls ``agents.register(name, PolicySubclass)`` when imported (see
``examples/my_controllers.py``). It is named either as an importable module (``my_controllers``; the
current directory is searched too, as ``python -m`` would) or as a ``.py`` file path. An installed
distribution can instead declare::

    [project.entry-points."lanenav.controllers"]
    pd-lat = "my_pkg.controllers:PDLatPolicy"   # a Policy subclass: registered under the entry-point name
    more = "my_pkg.more"                        # a module: importing it registers its controllers

:func:`load` imports both (entry points once per process) and remembers the module specs, so that
:func:`specs` can be handed to worker processes (the pool initializer ``lanenav_gym.workers.init_worker``
and the dask worker plugin ``agents.dask_plugin.LoadControllers`` call :func:`load` there): every
process sees the same registry.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path
from typing import Any, Iterable

from lanenav_gym.errors import ConfigError

GROUP = "lanenav.controllers"

#: one resolved plugin: (module name, directory to put on sys.path or None, .py file path or None)
Spec = tuple[str, "str | None", "str | None"]

_LOADED: dict[str, Spec] = {}
_ENTRY_POINTS_DONE = False
#: plugin-registered name -> where it came from (module or "entry point NAME")
ORIGIN: dict[str, str] = {}
_CURRENT: list[str] = []


class PluginError(ConfigError):
    """A plugin module that cannot be found or fails to import (names the module and the cause)."""


def resolve(text: str | tuple, cwd: str | None = None) -> Spec:
    """The :data:`Spec` of ``text``: a module name or a ``.py`` path (relative to ``cwd``)."""
    if isinstance(text, (tuple, list)):
        name, folder, file = text
        return (str(name), folder, file)
    if not isinstance(text, str) or not text.strip():
        raise PluginError(f"--plugin needs a module name or a .py file, got {text!r}")
    text = text.strip()
    base = Path(cwd or os.getcwd())
    if text.endswith(".py") or os.sep in text or "/" in text:
        path = (base / text).resolve()
        if not path.is_file():
            raise PluginError(f"plugin file {text!r} does not exist ({path})")
        return (path.stem, None, str(path))
    if importlib.util.find_spec(text.split(".")[0]) is None:
        head = text.split(".")[0]
        if (base / f"{head}.py").is_file() or (base / head / "__init__.py").is_file():
            return (text, str(base.resolve()), None)
        raise PluginError(f"plugin module {text!r} not found (not importable, and no {head}.py in {base}); "
                          f"pass a module on PYTHONPATH or a path such as path/to/{head}.py")
    return (text, None, None)


def _import(spec: Spec) -> None:
    name, folder, file = spec
    try:
        if file is not None:
            if name in sys.modules and getattr(sys.modules[name], "__file__", None) == file:
                return
            mspec = importlib.util.spec_from_file_location(name, file)
            if mspec is None or mspec.loader is None:
                raise PluginError(f"cannot load plugin file {file!r}")
            mod = importlib.util.module_from_spec(mspec)
            sys.modules[name] = mod  # so classes pickle by reference, the same in workers
            try:
                mspec.loader.exec_module(mod)
            except BaseException:
                sys.modules.pop(name, None)
                raise
        else:
            if folder is not None and folder not in sys.path:
                sys.path.insert(0, folder)
            importlib.import_module(name)
    except PluginError:
        raise
    except Exception as exc:
        raise PluginError(f"plugin {file or name!r} failed to import: {type(exc).__name__}: {exc}") from exc


def load(plugins: Iterable[str | Spec] = (), entry_points: bool = True) -> list[Spec]:
    """Import plugin modules (names, ``.py`` paths or :data:`Spec` tuples) and, once per process, the
    ``lanenav.controllers`` entry points. Idempotent. Returns the resolved specs of ``plugins``."""
    out = []
    for p in plugins:
        spec = resolve(p)
        key = spec[2] or spec[0]
        if key not in _LOADED:
            _CURRENT.append(spec[0])
            try:
                _import(spec)
            finally:
                _CURRENT.pop()
            _LOADED[key] = spec
        out.append(spec)
    if entry_points:
        load_entry_points()
    return out


def load_entry_points() -> None:
    """Load the ``lanenav.controllers`` entry points (once): a Policy subclass is registered under the
    entry-point name, a module is imported (it registers its own controllers)."""
    global _ENTRY_POINTS_DONE
    if _ENTRY_POINTS_DONE:
        return
    _ENTRY_POINTS_DONE = True
    from importlib.metadata import entry_points

    import agents
    from agents.base import Policy

    for ep in entry_points(group=GROUP):
        _CURRENT.append(f"entry point {ep.name} ({ep.value})")
        try:
            obj = ep.load()
        except Exception as exc:
            raise PluginError(f"entry point {ep.name!r} = {ep.value!r} of group {GROUP!r} failed to load: "
                              f"{type(exc).__name__}: {exc}") from exc
        finally:
            _CURRENT.pop()
        if isinstance(obj, type) and issubclass(obj, Policy):
            if agents._normalise(ep.name) not in agents._REGISTRY:
                _CURRENT.append(f"entry point {ep.name}")
                try:
                    agents.register(ep.name, obj)
                except (ValueError, TypeError) as exc:
                    raise PluginError(f"entry point {ep.name!r} = {ep.value!r} of group {GROUP!r}: "
                                      f"{exc}") from exc
                finally:
                    _CURRENT.pop()


def current_origin() -> str | None:
    """The plugin being imported right now (``agents.register`` records it), or None."""
    return _CURRENT[-1] if _CURRENT else None


def source(controller: str) -> dict[str, str]:
    """Where a registered (non built-in) controller comes from, for ``schedule.json``'s ``meta``:
    ``{"controller_module": ..., "plugin": <--plugin value to load it>}``; ``{}`` for built-ins."""
    import agents

    cls = agents.get_class(controller)
    if agents._normalise(controller) in agents._BUILTIN:
        return {}
    out = {"controller_module": cls.__module__}
    for spec in _LOADED.values():
        if spec[0] == cls.__module__:
            out["plugin"] = spec[2] or spec[0]
    origin = ORIGIN.get(agents._normalise(controller))
    if origin is not None and origin.startswith("entry point"):
        out["plugin"] = origin
    return out


def specs() -> tuple[Spec, ...]:
    """The plugin modules loaded in this process, in load order (hand them to workers)."""
    return tuple(_LOADED.values())
