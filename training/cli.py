"""A typed `Args` dataclass as a command line: one flag per field, its docstring as the help."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import typing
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
