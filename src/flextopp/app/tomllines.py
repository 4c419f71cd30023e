"""Where each key of a TOML text starts: the 1-based line of every key path
(:func:`key_lines`), so that an error in a case file names its line.

:mod:`tomllib` gives no positions; this small scanner finds the line where each key (or array
element) of the file starts.  It runs only on text tomllib has accepted, and never raises.
"""

from __future__ import annotations

import tomllib
from typing import Mapping, Sequence, Union

__all__ = ["KeyPath", "key_lines", "line_of"]

#: a key's path: table and key names, and array indices (``("path", "waypoints", 2)``)
KeyPath = tuple[Union[str, int], ...]


_PUNCT = "[]{},="
_BARE_STOP = frozenset(" \t\r\n#[]{},=\"'")


def _string_end(text: str, i: int) -> int:
    """Index just past the string literal starting at ``text[i]`` (a quote)."""
    q, n = text[i], len(text)
    basic = q == '"'
    if text.startswith(q * 3, i):
        j = i + 3
        while j < n:
            if basic and text[j] == "\\":
                j += 2
            elif text.startswith(q * 3, j):
                j += 3
                for _ in range(2):          # up to two quotes of the content may follow
                    if j < n and text[j] == q:
                        j += 1
                return j
            else:
                j += 1
        return n
    j = i + 1
    while j < n and text[j] != "\n":
        if basic and text[j] == "\\":
            j += 2
        elif text[j] == q:
            return j + 1
        else:
            j += 1
    return j


def _tokens(text: str) -> list[tuple[str, str, int]]:
    """(kind, text, line) tokens: punctuation, "str", "bare", "nl" and a final "eof";
    comments and blanks dropped."""
    out: list[tuple[str, str, int]] = []
    i, line, n = 0, 1, len(text)
    while i < n:
        c = text[i]
        if c == "\n":
            out.append(("nl", "", line))
            line += 1
            i += 1
        elif c in " \t\r":
            i += 1
        elif c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif c in _PUNCT:
            out.append((c, c, line))
            i += 1
        elif c in "\"'":
            j = _string_end(text, i)
            out.append(("str", text[i:j], line))
            line += text.count("\n", i, j)
            i = j
        else:
            j = i
            while j < n and text[j] not in _BARE_STOP:
                j += 1
            out.append(("bare", text[i:j], line))
            i = j
    out.append(("eof", "", line))
    return out


def _unquote(raw: str) -> str:
    if raw.startswith("'"):
        return raw.strip("'")
    try:
        return str(tomllib.loads(f"k = {raw}")["k"])
    except tomllib.TOMLDecodeError:
        return raw.strip('"')


class _KeyScanner:
    """Recursive descent over the tokens: headers ``[a.b]`` and ``[[a]]``, dotted keys,
    inline tables and (multi-line) arrays; records the first line of every key path."""

    def __init__(self, text: str) -> None:
        self.toks = _tokens(text)
        self.k = 0
        self.lines: dict[KeyPath, int] = {}
        self.aot_index: dict[KeyPath, int] = {}     # current index of each array of tables

    def peek(self) -> str:
        return self.toks[self.k][0]

    def line(self) -> int:
        return self.toks[self.k][2]

    def advance(self) -> tuple[str, str, int]:
        t = self.toks[self.k]
        if self.k < len(self.toks) - 1:
            self.k += 1
        return t

    def record(self, path: KeyPath, line: int, start: int = 1) -> None:
        for i in range(max(start, 1), len(path) + 1):
            self.lines.setdefault(path[:i], line)

    def key(self) -> list[str]:
        parts: list[str] = []
        while self.peek() in ("bare", "str"):
            kind, raw, _ = self.advance()
            if kind == "bare":
                parts.extend(p for p in raw.split(".") if p)
            else:
                parts.append(_unquote(raw))
        return parts

    def resolve(self, parts: Sequence[str]) -> KeyPath:
        """Insert the current index after every array-of-tables prefix."""
        out: list[str | int] = []
        for p in parts:
            out.append(p)
            idx = self.aot_index.get(tuple(out))
            if idx is not None:
                out.append(idx)
        return tuple(out)

    def skip_line(self) -> None:
        while self.peek() not in ("nl", "eof"):
            self.advance()

    def skip_newlines(self) -> None:
        while self.peek() == "nl":
            self.advance()

    def run(self) -> dict[KeyPath, int]:
        table: KeyPath = ()
        while self.peek() != "eof":
            kind, line = self.peek(), self.line()
            if kind == "nl":
                self.advance()
                continue
            if kind == "[":
                self.advance()
                aot = self.peek() == "["
                if aot:
                    self.advance()
                parts = self.key()
                if aot and parts:
                    path = self.resolve(parts[:-1]) + (parts[-1],)
                    idx = self.aot_index.get(path, -1) + 1
                    self.aot_index[path] = idx
                    table = path + (idx,)
                else:
                    table = self.resolve(parts)
                self.record(table, line)
            else:
                parts = self.key()
                if parts and self.peek() == "=":
                    self.advance()
                    full = table + tuple(parts)
                    self.record(full, line, start=len(table) + 1)
                    self.value(full)
            self.skip_line()
        return self.lines

    def value(self, path: KeyPath) -> None:
        kind = self.peek()
        if kind == "[":
            self.advance()
            idx = 0
            while True:
                self.skip_newlines()
                if self.peek() in ("]", "eof"):
                    self.advance()
                    return
                self.record(path + (idx,), self.line(), start=len(path) + 1)
                self.value(path + (idx,))
                self.skip_newlines()
                if self.peek() == ",":
                    self.advance()
                    idx += 1
                elif self.peek() == "]":
                    self.advance()
                    return
                else:
                    return
        if kind == "{":
            self.advance()
            while self.peek() not in ("}", "eof"):
                if self.peek() in (",", "nl"):
                    self.advance()
                    continue
                line = self.line()
                parts = self.key()
                if not parts or self.peek() != "=":
                    return
                self.advance()
                full = path + tuple(parts)
                self.record(full, line, start=len(path) + 1)
                self.value(full)
            self.advance()
            return
        while self.peek() not in (",", "]", "}", "nl", "eof"):
            self.advance()


def key_lines(text: str) -> dict[KeyPath, int]:
    """1-based line of every key path of a TOML text: ``("plan", "grid")`` for ``grid``
    under ``[plan]`` or for ``plan.grid = ...``, ``("path", "waypoints", 2)`` for the third
    element of an array.  Table headers count as the line of their table.  Returns what it
    found if the text is not valid TOML."""
    scanner = _KeyScanner(text)
    try:
        return scanner.run()
    except (IndexError, ValueError, RecursionError):      # pragma: no cover - defensive
        return scanner.lines


def line_of(lines: Mapping[KeyPath, int], path: KeyPath) -> int | None:
    """Line of ``path``, else of its longest recorded prefix (e.g. the table of a missing
    key)."""
    for i in range(len(path), 0, -1):
        line = lines.get(path[:i])
        if line is not None:
            return line
    return None
