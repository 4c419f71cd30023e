"""``flextopp examples [--copy DIR]``: the example case files and scripts shipped with flextopp.

They live once, in the checkout's top-level ``examples/`` folder, which setuptools installs
as the data package :mod:`flextopp.examples_data` (pyproject.toml's ``package-dir``); an
editable install maps that package onto ``examples/`` itself.  They are found through
:mod:`importlib.resources`, so a wheel and an editable install give the same files.

The case files name only built-in robots and paths (no file they refer to), so a copy plans
from any folder; their output files are written relative to the current directory.
"""

from __future__ import annotations

import argparse
import ast
import os
import re
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from ..errors import InvalidInputError

__all__ = ["PACKAGE", "case_files", "scripts", "describe", "listing", "copy_examples",
           "cmd_examples"]

#: the data package holding the shipped examples
PACKAGE = "flextopp.examples_data"

_WIDTH = 100          # a line of the listing longer than this is cut at a word, "..."


def _files(suffix: str) -> list[Traversable]:
    root = resources.files(PACKAGE)
    return sorted((f for f in root.iterdir() if f.is_file() and f.name.endswith(suffix)
                   and not f.name.startswith(("_", "."))), key=lambda f: f.name)


def case_files() -> list[Traversable]:
    """The shipped TOML case files, by name."""
    return _files(".toml")


def scripts() -> list[Traversable]:
    """The shipped Python example scripts (public API only), by name."""
    return _files(".py")


def _first_sentence(text: str, width: int = _WIDTH) -> str:
    """The first sentence (up to a full stop before a capital: "Fig. 2a" goes on), cut at a
    word to ``width`` characters."""
    text = " ".join(text.split())
    end = re.search(r"\.\s(?=[A-Z])", text)
    if end:
        text = text[:end.start() + 1]
    if len(text) > width:
        text = text[:width - 4].rsplit(" ", 1)[0] + " ..."
    return text


def describe(f: Traversable, width: int = _WIDTH) -> str:
    """One line about ``f``: the first sentence of a case file's leading comment block, or
    of a script's docstring, at most ``width`` characters."""
    text = f.read_text(encoding="utf-8")
    if f.name.endswith(".py"):
        try:
            doc = ast.get_docstring(ast.parse(text)) or ""
        except SyntaxError:
            doc = ""
        return _first_sentence(doc, width)
    lines: list[str] = []
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            lines.append(stripped.lstrip("#").strip())
        elif stripped or lines:
            break
    return _first_sentence(" ".join(lines), width)


def listing() -> str:
    """The text ``flextopp examples`` prints: one line per case file, then per script."""
    out = ["case files (flextopp plan FILE; flextopp batch FILE for one with a [sweep]):"]
    cases = case_files()
    width = max((len(f.name) for f in cases + scripts()), default=0)
    rest = _WIDTH - width - 4
    out += [f"  {f.name:<{width}}  {describe(f, rest)}" for f in cases]
    out.append("scripts (python FILE):")
    out += [f"  {f.name:<{width}}  {describe(f, rest)}" for f in scripts()]
    out.append("flextopp examples --copy DIR copies them into DIR.")
    return "\n".join(out)


def copy_examples(dest: str | os.PathLike[str]) -> list[Path]:
    """Copy every shipped case file and script into ``dest`` (created if missing) and return
    the paths written.  Nothing is copied if one of them exists already:
    :class:`InvalidInputError` names it."""
    folder = Path(dest)
    if folder.exists() and not folder.is_dir():
        raise InvalidInputError("--copy", "not a folder", value=str(folder))
    files = case_files() + scripts()
    for f in files:
        target = folder / f.name
        if target.exists() or target.is_symlink():
            raise InvalidInputError("--copy", "refusing to overwrite an existing file "
                                    "(nothing copied)", value=str(target))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError("--copy", f"cannot create the folder: {exc.strerror}",
                                value=str(folder)) from None
    written = []
    for f in files:
        target = folder / f.name
        try:
            with open(target, "xb") as fh:      # "x": never over a file made meanwhile
                fh.write(f.read_bytes())
        except FileExistsError:
            raise InvalidInputError("--copy", "refusing to overwrite an existing file",
                                    value=str(target)) from None
        except OSError as exc:
            raise InvalidInputError("--copy", f"cannot write: {exc.strerror}",
                                    value=str(target)) from None
        written.append(target)
    return written


def cmd_examples(args: argparse.Namespace) -> int:
    """``flextopp examples``: list the shipped examples, or with ``--copy DIR`` copy them."""
    if args.copy is None:
        print(listing())
        return 0
    for path in copy_examples(args.copy):
        print(f"  wrote {path}")
    return 0
