"""The one configuration loader: TOML files → frozen, validated dataclasses.

Every package writes its schema as frozen dataclasses (``stimuli/config.py``,
``experiment/config.py``, ``analysis/config.py``, the observer's in
``experiment/observers/image.py``) and reads its file with :func:`load_toml`,
so all of them follow the same rules and give the same messages.  Each field
declares its type by annotation and, where it has one, its admissible range or
values with :func:`check` in the field's metadata.  Supported field types:
``bool``, ``int``, ``float``, ``str``, ``tuple[T, ...]`` of those (a TOML list),
a nested dataclass (a TOML table), ``dict[str, str]`` (a table of strings) and
``dict[str, D]`` of a dataclass ``D`` (a table of tables).  A field whose
metadata has ``internal`` set is not a TOML key (e.g. ``source``, the file
the object was read from); where its metadata also has ``moved``, a TOML key of
that name is refused with that text (a setting that now lives elsewhere).

An unknown key, a wrong type or an impossible value is a :class:`ConfigError`
whose message names the file, the dotted key and what was expected, e.g.::

    config/default.toml: quantize.eps[2]: expected a number >= 0, got -3
"""
from __future__ import annotations

import dataclasses
import sys
import typing
from pathlib import Path

from stimuli.errors import UserError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class ConfigError(UserError):
    """A configuration file that cannot be used; the message says where and why."""


def check(lo=None, hi=None, lo_open=False, choices=None, nonempty=False) -> dict:
    """Field metadata for :func:`load_toml`: what values a field admits.

    Use as ``field(default=..., metadata=check(...))``.  For a list field the
    bounds and choices apply to every item.

    Parameters
    ----------
    lo, hi : number, optional
        Bounds; inclusive, except ``lo`` when ``lo_open`` is true.  NaN is never admitted.
    lo_open : bool
        ``value > lo`` instead of ``value >= lo``.
    choices : sequence, optional
        The admissible values.
    nonempty : bool
        For a list field: at least one item.

    Returns
    -------
    dict
        The metadata mapping.
    """
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "nonempty": nonempty}


def resolve_path(source: str, path: str, defaults_root: Path | None = None) -> Path:
    """``path`` from a config read from ``source``: absolute paths as they are, relative
    ones against the project root (the folder above ``config/``).  For built-in
    defaults (``source == "<defaults>"``) relative to ``defaults_root``, or as given."""
    p = Path(path)
    if p.is_absolute():
        return p
    if source == "<defaults>":
        return defaults_root / p if defaults_root is not None else p
    return Path(source).resolve().parent.parent / p


# --- building ---------------------------------------------------------------

def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        item = _type_name(typing.get_args(tp)[0]).split(" ", 1)[1]
        return f"a list of {'numbers' if item == 'number' else item + 's'}"
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(
        tp, getattr(tp, "__name__", str(tp)))


def _convert_scalar(value, tp, where: str):
    if tp is bool:
        ok = isinstance(value, bool)
    elif tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif tp is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif tp is str:
        ok = isinstance(value, str)
    else:  # pragma: no cover - a field type this module does not support (a schema's mistake)
        raise TypeError(tp)
    if not ok:
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    return value


def _check_value(value, meta: dict, tp, where: str):
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (lo is not None and (value <= lo if meta.get("lo_open") else value < lo)) or \
          (hi is not None and value > hi)
    if isinstance(value, float) and value != value:
        bad = True
    if bad:
        rng = []
        if lo is not None:
            rng.append(f"{'>' if meta.get('lo_open') else '>='} {lo}")
        if hi is not None:
            rng.append(f"<= {hi}")
        raise ConfigError(f"{where}: expected {_type_name(tp)} {' and '.join(rng)}, got {value!r}")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{where}: expected one of {', '.join(map(repr, choices))}, got {value!r}")


def build(cls, table: dict, where: str = ""):
    """The frozen dataclass ``cls`` from a parsed TOML ``table``, every value checked.

    Parameters
    ----------
    cls : dataclass type
        The schema; missing keys keep the field defaults.
    table : dict
        What :mod:`tomllib` read (or a sub-table of it).
    where : str
        The dotted key of ``table`` in the file, for messages ("" at the root).

    Returns
    -------
    cls
        The built object.

    Raises
    ------
    ConfigError
        An unknown key, a wrong type or a value outside its :func:`check` range,
        naming the dotted key (not the file: :func:`load_toml` adds it).
    """
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(table) - set(fields))
    moved = {f.name: f.metadata["moved"] for f in dataclasses.fields(cls) if f.metadata.get("moved")}
    gone = [k for k in unknown if k in moved]
    if gone:
        raise ConfigError(f"{where}.{gone[0]}".lstrip(".") + f": {moved[gone[0]]}")
    if unknown:
        key = f"{where}.{unknown[0]}".lstrip(".")
        raise ConfigError(f"{key}: unknown key (expected one of: {', '.join(fields)})")
    kwargs = {}
    for name, value in table.items():
        f, tp, key = fields[name], hints[name], f"{where}.{name}".lstrip(".")
        if dataclasses.is_dataclass(tp):
            kwargs[name] = build(tp, value, key)
            continue
        if typing.get_origin(tp) is dict:
            item_tp = typing.get_args(tp)[1]
            if dataclasses.is_dataclass(item_tp):
                # A table of named sub-tables, e.g. per-material overrides
                # ([simulate.conditions.alu] of config/experiment.toml): one dataclass each.
                if not isinstance(value, dict):
                    raise ConfigError(f"{key}: expected a table of tables, got {value!r}")
                kwargs[name] = {k: build(item_tp, v, f"{key}.{k}") for k, v in value.items()}
                continue
            if not isinstance(value, dict):
                raise ConfigError(f"{key}: expected a table of strings, got {value!r}")
            for k, item in value.items():
                if not isinstance(item, str):
                    raise ConfigError(f"{key}.{k}: expected a string, got {item!r}")
            kwargs[name] = dict(value)
            continue
        meta = dict(f.metadata)
        if typing.get_origin(tp) is tuple:
            if not isinstance(value, list):
                raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")
            if meta.get("nonempty") and not value:
                raise ConfigError(f"{key}: expected a non-empty list")
            item_tp = typing.get_args(tp)[0]
            items = []
            for k, item in enumerate(value):
                item = _convert_scalar(item, item_tp, f"{key}[{k}]")
                _check_value(item, meta, item_tp, f"{key}[{k}]")
                items.append(item)
            kwargs[name] = tuple(items)
        else:
            value = _convert_scalar(value, tp, key)
            _check_value(value, meta, tp, key)
            kwargs[name] = value
    return cls(**kwargs)


def load_toml(cls, path):
    """Read ``path`` as TOML and build the frozen dataclass ``cls`` from it, validated.

    Parameters
    ----------
    cls : dataclass type
        The schema of the whole file (see the module docstring for field types).
    path : str or Path

    Returns
    -------
    cls
        With its ``source`` field, if it has one, set to ``str(path)``.

    Raises
    ------
    ConfigError
        The file cannot be read, is not TOML, or a value does not fit the schema;
        the message starts with the file name.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{path}: cannot read configuration ({e.strerror})") from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})") from None
    try:
        obj = build(cls, table, "")
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    if any(f.name == "source" for f in dataclasses.fields(cls)):
        obj = dataclasses.replace(obj, source=str(path))
    return obj
