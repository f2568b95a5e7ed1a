"""The registry of methods: the built-in ones and those that join as plugins.

A method is found, by the name a user types, in this order:

1. the built-in methods (:mod:`linn_bench.methods.builtin`);
2. the entry points of the group ``linn_bench.methods`` that installed packages declare, e.g. in
   a plugin's ``pyproject.toml``::

       [project.entry-points."linn_bench.methods"]
       ffnn = "linn_bench_ffnn:METHOD"

   (the entry point's name must be the method's name);
3. ``package.module:attribute``, imported on the spot, for a method that is not installed.

The attribute is a :class:`~linn_bench.methods.protocol.Method` or a function of no arguments that
returns one. A method loaded from ``module:attribute`` is remembered under its name for the rest of
the process, so that the rest of the run (training, caches, the leaderboard) can name it.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
from importlib import metadata

from linn_bench.core.errors import UsageError
from linn_bench.methods.builtin import BUILTIN
from linn_bench.methods.protocol import Method

#: The entry-point group that plugins register their methods under.
ENTRY_POINT_GROUP = "linn_bench.methods"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_REF = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")

#: The built-in methods, by name.
METHODS: dict[str, Method] = {m.name: dataclasses.replace(m, ref=m.name) for m in BUILTIN}
_loaded: dict[str, Method] = {}
_plugins: dict[str, Method] | None = None
_plugin_errors: dict[str, str] = {}


def _coerce(obj: object, where: str) -> Method:
    """``obj`` as a Method: the object itself or what a no-argument factory returns."""
    if callable(obj) and not isinstance(obj, Method):
        try:
            obj = obj()
        except Exception as err:  # noqa: BLE001 - a plugin's own failure, reported in one line
            raise UsageError(f"method plugin {where}: calling it raised {type(err).__name__}: {err}") from None
    if not isinstance(obj, Method):
        raise UsageError(f"method plugin {where} is a {type(obj).__name__}, not a linn_bench.methods.Method "
                         f"(see docs/plugins.md)")
    if not _NAME.match(obj.name):
        raise UsageError(f"method plugin {where}: name {obj.name!r} must be 1-64 letters, digits, '.', '_' or '-'")
    if obj.name in METHODS:
        raise UsageError(f"method plugin {where}: name {obj.name!r} is a built-in method's")
    path = obj.hyperparams_path
    if path is not None and not path.is_file():
        raise UsageError(f"method plugin {where}: its hyperparams file {path} does not exist")
    return obj


def _load_ref(ref: str) -> object:
    module_name, _, attr = ref.partition(":")
    try:
        obj: object = importlib.import_module(module_name)
    except ImportError as err:
        raise UsageError(f"method plugin {ref}: cannot import {module_name} ({err})") from None
    except Exception as err:  # noqa: BLE001 - the plugin's module failed while importing
        raise UsageError(f"method plugin {ref}: importing {module_name} raised {type(err).__name__}: {err}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise UsageError(f"method plugin {ref}: {module_name} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def plugins() -> dict[str, Method]:
    """The methods that installed packages register under :data:`ENTRY_POINT_GROUP`, by name.

    A plugin that fails to load is left out here; naming it (:func:`get_method`) gives its error.
    """
    global _plugins
    if _plugins is None:
        found: dict[str, Method] = {}
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            dist = getattr(ep.dist, "name", None) or "an installed package"
            where = f"{ep.name!r} (entry point {ep.value} of {dist})"
            try:
                method = _coerce(ep.load(), where)
                if method.name != ep.name:
                    raise UsageError(f"method plugin {where}: its Method is named {method.name!r}; "
                                     f"the entry point must carry the method's name")
            except UsageError as err:
                _plugin_errors[ep.name] = str(err)
                continue
            except Exception as err:  # noqa: BLE001 - importing the plugin failed
                _plugin_errors[ep.name] = f"method plugin {where}: loading it raised {type(err).__name__}: {err}"
                continue
            found[method.name] = dataclasses.replace(method, source=f"entry point of {dist}", ref=method.name)
        _plugins = found
    return _plugins


def plugin_errors() -> dict[str, str]:
    """The installed plugins that failed to load: their entry-point name and the one-line error."""
    plugins()
    return dict(_plugin_errors)


def all_methods() -> dict[str, Method]:
    """Every method a name finds: the built-in ones, the installed plugins, those loaded by reference."""
    return {**METHODS, **plugins(), **_loaded}


def get_method(name: str | Method) -> Method:
    """The method of a name (built-in or plugin) or of ``package.module:attribute``.

    Raises:
        UsageError: one line naming the valid methods, or the plugin and what is wrong with it.
    """
    if isinstance(name, Method):
        return name
    name = str(name)
    if name in METHODS:
        return METHODS[name]
    if name in _loaded:
        return _loaded[name]
    found = plugins()
    if name in found:
        return found[name]
    if name in _plugin_errors:
        raise UsageError(_plugin_errors[name])
    if ":" in name:
        if not _REF.match(name):
            raise UsageError(f"--method {name!r}: a plugin reference is package.module:attribute")
        method = _coerce(_load_ref(name), name)
        known = all_methods().get(method.name)
        if known is not None:
            if (known.build_model, known.build_controller) == (method.build_model, method.build_controller):
                return known  # the installed plugin itself, named by reference
            raise UsageError(f"method plugin {name}: name {method.name!r} is already taken by {known.source}")
        method = dataclasses.replace(method, source=name, ref=name)
        _loaded[method.name] = method
        return method
    raise UsageError(f"unknown method {name!r}; choose from: {', '.join(all_methods())} "
                     f"(or a plugin as package.module:attribute)")


def dynamics_methods() -> list[str]:
    """Methods that train a model of their own (what ``train`` and ``identify`` accept)."""
    return [m.name for m in all_methods().values() if m.learned and m.trained_as is None]
