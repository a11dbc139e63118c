"""A typed `Args` dataclass as a command line (one flag per field, its docstring as the help),
and the checks that end bad input in `error: ...` with exit status 2 before a run starts."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import os
import sys
import textwrap
import typing
from pathlib import Path
from typing import Any


def field_docs(cls: type) -> dict[str, str]:
    """{field name: the string literal right after its definition} for a dataclass and its bases."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for node, nxt in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                docs[node.target.id] = nxt.value.value
    return docs


def _base_type(tp: Any) -> tuple[type, bool]:
    """(element type, is a list) for str / int / float / bool, optional or list-of."""
    origin = typing.get_origin(tp)
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if origin in (list, tuple):
        return args[0], True
    if args and origin is not None:  # X | None
        return _base_type(args[0])
    return tp, False


def build_parser(cls: type, description: str | None = None) -> argparse.ArgumentParser:
    """An argparse parser whose flags are `cls`'s fields (underscores become dashes).

    Defaults are suppressed, so `parse_given` returns only what the user typed; list fields are
    repeatable flags, bool fields get `--x / --no-x`.
    """
    ap = argparse.ArgumentParser(description=description, argument_default=argparse.SUPPRESS,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, is_list = _base_type(hints[f.name])
        default = (f.default if f.default is not dataclasses.MISSING
                   else f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        help_ = f"{docs.get(f.name, '')} (default: {default!r})".replace("%", "%%")
        flag = "--" + f.name.replace("_", "-")
        if tp is bool:
            ap.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, help=help_)
        elif is_list:
            ap.add_argument(flag, dest=f.name, action="append", type=tp, help=help_ + "; repeatable")
        else:
            ap.add_argument(flag, dest=f.name, type=tp, help=help_)
    return ap


def parse_given(cls: type, argv: list[str] | None = None, description: str | None = None) -> dict:
    """Only the fields given on the command line, {name: value}."""
    return vars(build_parser(cls, description).parse_args(argv))


def fail(message: str) -> typing.NoReturn:
    """End a command-line run on bad input: `<prog>: error: message` on stderr, exit status 2
    (argparse's convention, so every bad input ends alike)."""
    print(f"{Path(sys.argv[0]).name}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def flag(name: str) -> str:
    """The command-line spelling of a field name ('hp x' stays as `--hp x`)."""
    return "--" + (name if " " in name else name.replace("_", "-"))


def check_int(name: str, value: Any, lo: int, hi: int) -> int:
    """`value` if it is an integer in [lo, hi], else ValueError naming the flag."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{flag(name)} must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def check_float(name: str, value: Any, lo: float, hi: float, open_low: bool = False) -> float:
    """`value` as a float if it is a finite number in [lo, hi] ((lo, hi] with `open_low`)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{flag(name)} must be a number, got {value!r}")
    x = float(value)
    if not (math.isfinite(x) and (lo < x if open_low else lo <= x) and x <= hi):
        raise ValueError(f"{flag(name)} must be in {'(' if open_low else '['}{lo}, {hi}], got {value!r}")
    return x


def _nearest_existing(path: Path) -> Path:
    for p in (path, *path.parents):
        if p.exists():
            return p
    return Path(".")


def _check_creatable(name: str, path: Path) -> None:
    base = _nearest_existing(path.parent if not path.exists() else path)
    if not base.is_dir():
        raise ValueError(f"{flag(name)} {str(path)!r}: {str(base)!r} is not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ValueError(f"{flag(name)} {str(path)!r}: {str(base)!r} is not writable")


def check_output_file(name: str, value: str) -> Path:
    """An output file path that can be written: a regular file or a new name in a writable
    directory (which may not exist yet); ValueError naming the flag otherwise."""
    path = Path(value)
    if path.exists() and not path.is_file():
        raise ValueError(f"{flag(name)} {value!r} exists and is not a regular file")
    if path.is_file() and not os.access(path, os.W_OK):
        raise ValueError(f"{flag(name)} {value!r} is not writable")
    _check_creatable(name, path.parent if path.is_file() else path)
    return path


def check_output_dir(name: str, value: str) -> Path:
    """An output directory: an existing writable one, or one that can be created."""
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag(name)} {value!r} exists and is not a directory")
    _check_creatable(name, path)
    return path


def check_sections(name: str, value: str, doc: Any) -> dict[str, Any]:
    """`doc` if it maps section names (env, adapter, train, ppo, sac, ...) to mappings (the
    `scenario` entry excepted), so that every `doc.get(section, {})` is a mapping."""
    if not isinstance(doc, dict) or not all(isinstance(v, dict) or k == "scenario" for k, v in doc.items()):
        raise ValueError(f"{flag(name)} {value!r} must map section names (env, adapter, train, "
                         "ppo, sac) to mappings")
    return doc
