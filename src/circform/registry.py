"""One registry per extension point, resolved lazily from ``"module:attr"`` strings.

Each layer owns the registry of its kinds (:data:`circform.laws.LAWS`,
:data:`circform.graphs.GRAPHS`, :data:`circform.sensing.SENSORS`,
:data:`circform.dynamics.ACTUATORS`, :data:`circform.plants.PLANTS`,
:data:`circform.sim.BACKENDS`), in the style of Gymnasium's
``register(id, entry_point="module:Class")``: a name, where the object lives, and the module is
imported only when the name is first resolved. Config validation, the CLI, the ROS controller,
summaries and sweeps read these registries and keep no kind list of their own.

A name that is not registered but has the form ``"package.module:attr"`` is resolved by import,
so a user's own class works everywhere a built-in kind does (``[law] kind = "mylaws:MyLaw"``).

A kind is built from its config section by :meth:`Registry.build`: the class's
``from_config(params, ctx)`` classmethod when it has one (it must reject unknown keys with a
:class:`~circform.errors.ConfigError` naming ``section.key``), else its constructor's keyword
parameters, checked against the section's keys (:func:`build_from_signature`).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from circform.errors import ConfigError


@dataclass
class _Entry:
    entry_point: Any
    meta: dict[str, Any] = field(default_factory=dict)
    loaded: Any = None
    is_loaded: bool = False


def load_entry_point(entry_point: str, *, field_name: str = "kind") -> Any:
    """Import ``"package.module:attr"`` (``attr`` may be dotted) and return the attribute."""
    module_name, sep, attr = entry_point.partition(":")
    if not sep or not module_name or not attr:
        raise ConfigError(field_name, entry_point, "expected 'package.module:attr'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(
            field_name, entry_point, f"cannot import module {module_name!r} ({exc})"
        ) from None
    obj: Any = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ConfigError(
                field_name, entry_point, f"module {module_name!r} has no attribute {attr!r}"
            ) from None
    return obj


def entry_point_of(obj: Any) -> str:
    """``"module:qualname"`` of a class or function (what :func:`load_entry_point` resolves)."""
    return f"{obj.__module__}:{obj.__qualname__}"


class Registry:
    """Named kinds of one layer.

    Args:
        layer: the config section whose ``kind`` names an entry (``"law"``, ``"sensing"``,
            ``"sim.backend"``, ...); errors name the field ``f"{layer}.kind"``.
        default: the kind a missing ``kind`` key means (None: the key is required).
    """

    def __init__(self, layer: str, *, default: str | None = None) -> None:
        self.layer = layer
        self.default = default
        self._entries: dict[str, _Entry] = {}

    @property
    def field(self) -> str:
        return self.layer if "." in self.layer else f"{self.layer}.kind"

    def register(self, name: str, entry_point: Any, **meta: Any) -> None:
        """Register ``name``: ``entry_point`` is a ``"module:attr"`` string or the object itself.

        ``meta`` is free-form information about the kind that readers of the registry may use
        (e.g. ``fused="balancing"``, ``auto=True``). Registering a name twice with another entry
        point is an error.
        """
        if not isinstance(name, str) or not name or ":" in name:
            raise ValueError(f"registry {self.layer}: bad name {name!r}")
        old = self._entries.get(name)
        if old is not None and old.entry_point is not entry_point:
            if old.entry_point != entry_point:
                raise ValueError(f"registry {self.layer}: {name!r} is already registered")
        self._entries[name] = _Entry(entry_point, dict(meta))

    def names(self) -> tuple[str, ...]:
        """Registered names, in registration order."""
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self):
        return iter(self._entries)

    def meta(self, name: str) -> Mapping[str, Any]:
        """The ``meta`` a registered name was given (empty for a ``"module:attr"`` string)."""
        if name in self._entries:
            return self._entries[name].meta
        self._check_name(name)
        return {}

    def _check_name(self, name: Any) -> None:
        if not isinstance(name, str) or ":" not in name:
            allowed = ", ".join(self._entries) or "none registered"
            raise ConfigError(
                self.field, name, f"allowed: {allowed}, or a 'package.module:attr' of your own"
            )

    def resolve(self, name: str) -> Any:
        """The object registered under ``name``, importing it on first use.

        A ``"package.module:attr"`` that is not registered is imported directly (a user's
        extension). An unknown name is a :class:`~circform.errors.ConfigError` listing the
        allowed names.
        """
        entry = self._entries.get(name) if isinstance(name, str) else None
        if entry is None:
            self._check_name(name)
            return load_entry_point(name, field_name=self.field)
        if not entry.is_loaded:
            ep = entry.entry_point
            entry.loaded = (
                load_entry_point(ep, field_name=self.field) if isinstance(ep, str) else ep
            )
            entry.is_loaded = True
        return entry.loaded

    def name_of(self, obj: Any) -> str:
        """The registered name of a class (or an instance's class), else ``"module:qualname"``."""
        cls = obj if inspect.isclass(obj) or inspect.isfunction(obj) else type(obj)
        for name, entry in self._entries.items():
            ep = entry.entry_point
            if ep is cls or (isinstance(ep, str) and ep == entry_point_of(cls)):
                return name
        return entry_point_of(cls)

    def build(self, params: Mapping[str, Any] | None, ctx: Any = None) -> Any:
        """Build the kind named by ``params["kind"]`` from the rest of ``params``.

        Uses the kind's ``from_config(params, ctx)`` when it has one, else
        :func:`build_from_signature`.
        """
        params = dict(params or {})
        kind = params.pop("kind", self.default)
        if kind is None:
            raise ConfigError(self.field, None, f"required; allowed: {', '.join(self.names())}")
        obj = self.resolve(kind)
        section = self.layer
        from_config = getattr(obj, "from_config", None)
        if from_config is not None:
            return from_config(params, ctx)
        if callable(obj):
            return build_from_signature(obj, params, section=section, kind=kind)
        raise ConfigError(self.field, kind, "is neither a class nor has a from_config")


def take_params(
    params: Mapping[str, Any],
    section: str,
    kind: str,
    allowed: Iterable[str],
    *,
    required: Iterable[str] = (),
) -> dict[str, Any]:
    """``params`` after checking every key is in ``allowed`` and every ``required`` one is given."""
    allowed = tuple(allowed)
    for key in params:
        if key not in allowed:
            raise ConfigError(
                f"{section}.{key}",
                params[key],
                f"unknown key for kind '{kind}'; allowed: {', '.join(allowed) or 'none'}",
            )
    for key in required:
        if params.get(key) is None:
            raise ConfigError(f"{section}.{key}", None, f"required by kind '{kind}'")
    return {k: v for k, v in params.items() if v is not None}


def signature_params(obj: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(allowed, required)`` keyword parameters of a class's constructor or a function."""
    sig = inspect.signature(obj)
    allowed, required = [], []
    for p in sig.parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD, p.POSITIONAL_ONLY):
            continue
        allowed.append(p.name)
        if p.default is p.empty:
            required.append(p.name)
    return tuple(allowed), tuple(required)


def build_from_signature(obj: Any, params: Mapping[str, Any], *, section: str, kind: str) -> Any:
    """``obj(**params)`` after checking the keys against ``obj``'s keyword parameters."""
    allowed, required = signature_params(obj)
    return obj(**take_params(params, section, kind, allowed, required=required))
