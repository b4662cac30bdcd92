"""Validation of TOML-shaped values, each error naming the path of its field.

The scenario (`tune._scenario`) and its ``[random]`` table (`tune._disturbance`) check
every value where it enters with these, and turn a ``[[pushes]]`` table into a
`sim.Push`: ``pushes[1].duration: must be > 0, got -0.2``.
"""

from __future__ import annotations

import difflib
import enum
import math
from collections.abc import Mapping, Sequence
from typing import Any

from ._errors import TuneError


class _FieldError(TuneError):
    """A `TuneError` about one field; parsers prefix the path of the enclosing table."""

    def __init__(self, path: str, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message

    def under(self, prefix: str) -> _FieldError:
        if not self.path:
            return _FieldError(prefix, self.message)
        sep = "" if self.path.startswith("[") else "."
        return _FieldError(f"{prefix}{sep}{self.path}", self.message)


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _FieldError(path, f"expected a number, got {value!r}")
    if not math.isfinite(value):
        raise _FieldError(path, f"must be finite, got {value!r}")
    return float(value)


def _integer(value: Any, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _FieldError(path, f"expected an integer, got {value!r}")
    return int(value)


def _string(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise _FieldError(path, f"expected a string, got {value!r}")
    return value


def _boolean(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise _FieldError(path, f"expected true or false, got {value!r}")
    return value


def _table(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise _FieldError(path, f"expected a table, got {value!r}")
    return value


def _enum(cls: type[enum.Enum], value: Any, path: str) -> Any:
    if isinstance(value, cls):
        return value
    valid = ", ".join(repr(m.value) for m in cls)
    try:
        return cls(value)
    except ValueError:
        raise _FieldError(path, f"unknown value {value!r}; valid: {valid}") from None


def _check_keys(table: Mapping[str, Any], valid: Sequence[str], path: str) -> None:
    for key in table:
        if key not in valid:
            close = difflib.get_close_matches(str(key), valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            where = f"{path}." if path else ""
            raise _FieldError(f"{where}{key}", f"unknown key{hint}; valid keys: {', '.join(valid)}")


def _positive(value: float, path: str) -> float:
    if not value > 0:
        raise _FieldError(path, f"must be > 0, got {value:g}")
    return value


def _nonnegative(value: float, path: str) -> float:
    if not value >= 0:
        raise _FieldError(path, f"must be >= 0, got {value:g}")
    return value


#: The keys of a push table.
PUSH_KEYS: tuple[str, ...] = ("force", "start", "duration", "link")


def push_from_dict(table: Any, path: str) -> Any:
    """A `sim.Push` from a ``[[pushes]]`` table (force [N], start and duration [s], link).

    Raises:
        _FieldError: under ``path``: not a table, an unknown or missing key, a bad value.
    """
    import sim

    p = _table(table, path)
    _check_keys(p, PUSH_KEYS, path)
    for k in ("force", "start", "duration"):
        if k not in p:
            raise _FieldError(f"{path}.{k}", "missing")
    force = p["force"]
    if isinstance(force, str) or not isinstance(force, Sequence) or len(force) != 3:
        raise _FieldError(f"{path}.force", f"expected 3 numbers [fx, fy, fz], got {force!r}")
    force = tuple(_number(f, f"{path}.force[{i}]") for i, f in enumerate(force))
    start = _nonnegative(_number(p["start"], f"{path}.start"), f"{path}.start")
    duration = _positive(_number(p["duration"], f"{path}.duration"), f"{path}.duration")
    link = p.get("link")
    if link is not None:
        _string(link, f"{path}.link")
    return sim.Push(force=force, start=start, duration=duration, link=link)


def push_to_dict(push: Any) -> dict[str, Any]:
    """A `sim.Push` as the table `push_from_dict` reads (``link`` only when set)."""
    d: dict[str, Any] = {
        "force": list(push.force),
        "start": push.start,
        "duration": push.duration,
    }
    if push.link is not None:
        d["link"] = push.link
    return d
