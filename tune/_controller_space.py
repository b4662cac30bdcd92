"""Whole-body and MPC names of a weight space: ``wbc.<field>`` and ``mpc.<field>``.

A `WeightSpace` may tune, next to the planner's α, β, γ, the numeric fields of the MPC's
cost weights `wbc.WholeBodyWeights` (``wbc.com``, ``wbc.wrench``, ``wbc.torque``, ...)
and of its settings `wbc.MPCSettings` (``mpc.iterations``, an integer, ...). The valid
names are read from the dataclasses' fields at run time, so a weight added to
`wbc.WholeBodyWeights` can be tuned without touching `tune`. A field is numeric if its
type is ``int``, ``float`` or ``float | None`` (``bool`` is not); ``MPCSettings.weights``
is the `WholeBodyWeights` itself and is not a name.

An evaluation applies a point to the controller's settings (`apply`): ``mpc.*`` values
become `MPCSettings` keyword arguments (integers rounded), ``wbc.*`` values replace those
fields of the robot's default whole-body weights (`wbc.default_weights`, the ones the MPC
uses when given none), every other weight keeping its default.

This module imports `wbc` only when a controller name is used, so scenarios that tune the
planner alone load without it.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Mapping
from typing import Any

__all__ = [
    "PREFIXES",
    "apply",
    "check_value",
    "default_value",
    "field_kind",
    "is_controller_name",
    "name_error",
    "valid_names",
]

#: Name prefix → the `wbc` dataclass whose numeric fields it names.
PREFIXES: dict[str, str] = {"wbc": "WholeBodyWeights", "mpc": "MPCSettings"}
#: Fields of those classes that are not tunable numbers though their type might say so.
_EXCLUDED: dict[str, tuple[str, ...]] = {"wbc": (), "mpc": ("weights",)}


def is_controller_name(name: str) -> bool:
    """True for a name of the form ``wbc.<x>`` or ``mpc.<x>`` (valid or not)."""
    prefix, dot, _ = name.partition(".")
    return bool(dot) and prefix in PREFIXES


def _cls(prefix: str) -> type:
    import wbc

    return getattr(wbc, PREFIXES[prefix])


def _kind(hint: Any, default: Any) -> type | None:
    """int or float for a numeric field type, else None."""
    if hint is bool:
        return None
    if hint in (int, float):
        return hint
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and args[0] in (int, float):
            return args[0]
        return None
    if hint is None and isinstance(default, int | float) and not isinstance(default, bool):
        return type(default)
    return None


def _numeric_fields(prefix: str) -> dict[str, type]:
    cls = _cls(prefix)
    try:
        hints = typing.get_type_hints(cls)
    except (NameError, TypeError):  # an annotation that does not resolve: use the defaults
        hints = {}
    out: dict[str, type] = {}
    for f in dataclasses.fields(cls):
        if f.name in _EXCLUDED[prefix]:
            continue
        default = f.default if f.default is not dataclasses.MISSING else None
        kind = _kind(hints.get(f.name), default)
        if kind is not None:
            out[f.name] = kind
    return out


def valid_names(prefix: str) -> tuple[str, ...]:
    """Every tunable name under ``prefix`` (``"wbc"`` or ``"mpc"``), in field order."""
    return tuple(f"{prefix}.{n}" for n in _numeric_fields(prefix))


def field_kind(name: str) -> type:
    """int or float: the type of the field a valid controller name refers to."""
    prefix, _, field = name.partition(".")
    return _numeric_fields(prefix)[field]


def name_error(name: str) -> str | None:
    """Why ``name`` (a ``wbc.``/``mpc.`` name) is not tunable, with the valid choices; or None."""
    prefix, _, field = name.partition(".")
    fields = _numeric_fields(prefix)
    if field in fields:
        return None
    valid = valid_names(prefix)
    close = difflib.get_close_matches(name, valid, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    what = "whole-body weight" if prefix == "wbc" else "MPC setting"
    return (
        f"unknown {what} {name!r}{hint}: not a numeric field of wbc.{PREFIXES[prefix]}; "
        f"valid: {', '.join(valid)}"
    )


def default_value(name: str) -> float:
    """The MPC's default of a controller name: G1's `wbc.MPC_WEIGHTS` for ``wbc.*`` (other
    robots get those rescaled, see `wbc.default_weights`), `wbc.MPCSettings`' for ``mpc.*``.
    NaN when the default is None (``mpc.ankle_torque_scale``)."""
    import wbc

    prefix, _, field = name.partition(".")
    source = wbc.MPC_WEIGHTS if prefix == "wbc" else wbc.MPCSettings()
    if hasattr(source, field):
        value = getattr(source, field)
    else:  # a field newer than the defaults instance: the class default
        f = next(f for f in dataclasses.fields(_cls(prefix)) if f.name == field)
        value = None if f.default is dataclasses.MISSING else f.default
    return float("nan") if value is None else float(value)


def check_value(name: str, value: float) -> str | None:
    """Why the controller rejects ``value`` for ``name`` on its own, or None."""
    import wbc

    prefix, _, field = name.partition(".")
    v: Any = round(value) if field_kind(name) is int else float(value)
    try:
        if prefix == "wbc":
            dataclasses.replace(wbc.MPC_WEIGHTS, **{field: v})
        else:
            wbc.MPCSettings(**{field: v})
    except (ValueError, TypeError) as e:
        return str(e)
    return None


def apply(settings: Any, values: Mapping[str, float]) -> Any:
    """The controller settings (a `wbc.MPCSettings`) with a point's controller values
    put in.

    Args:
        settings: the scenario's ``controller_settings`` (`wbc.MPCSettings`; None: the
            defaults).
        values: {controller name: value} (tuned and fixed ones); the ``wbc.*`` ones go
            into ``weight_overrides``, which the MPC puts over the walked robot's own
            default weights.

    Returns:
        A new `wbc.MPCSettings`.
    """
    import wbc

    settings = wbc.MPCSettings() if settings is None else settings
    fields: dict[str, Any] = {}
    body: dict[str, float] = {}
    for name, value in values.items():
        prefix, _, field = name.partition(".")
        if prefix == "wbc":
            body[field] = float(value)
        else:
            fields[field] = round(value) if field_kind(name) is int else float(value)
    if body:
        fields["weight_overrides"] = {**(settings.weight_overrides or {}), **body}
    return dataclasses.replace(settings, **fields)
