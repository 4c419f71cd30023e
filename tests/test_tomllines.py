"""The TOML key-line scanner alone (:mod:`flextopp.app.tomllines`): hand-written cases of
every TOML construct, and every key of the example case files as :mod:`tomllib` reads them."""

import tomllib
from pathlib import Path

import pytest

from flextopp.app.tomllines import key_lines, line_of

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_key_lines():
    text = """# [not] = 1
a.b = 1            # dotted at top level
"q.k" = "x [y] = 2 # z"
[t]
m = '''
[fake]
'''
arr = [
  1,
  { c = 3 },
]
[t.sub]
k = 2
[[list]]
x = 1
[[list]]
x = 2
[list.inner]
y = 3
"""
    lines = key_lines(text)
    assert lines[("a", "b")] == 2 and lines[("a",)] == 2
    assert lines[("q.k",)] == 3
    assert lines[("t",)] == 4 and lines[("t", "m")] == 5 and ("fake",) not in lines
    assert lines[("t", "arr")] == 8 and lines[("t", "arr", 0)] == 9
    assert lines[("t", "arr", 1, "c")] == 10
    assert lines[("t", "sub")] == 12 and lines[("t", "sub", "k")] == 13
    assert lines[("list", 0, "x")] == 15 and lines[("list", 1, "x")] == 17
    assert lines[("list", 1, "inner", "y")] == 19
    assert key_lines("[a]\r\nb = [\r\n 1,\r\n 2]\r\n")[("a", "b", 1)] == 4
    assert key_lines("[a\nb = ") == {("a",): 1, ("a", "b"): 2}   # never raises


def _paths(data, prefix=()):
    """Every key path of a parsed TOML document (array elements by index)."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.toml")))
def test_every_key_tomllib_reads_has_its_line(name):
    # the independent reading: tomllib's keys; the line: where the key's text stands
    text = (EXAMPLES / name).read_text()
    lines = key_lines(text)
    rows = text.splitlines()
    for path in _paths(tomllib.loads(text)):
        assert path in lines, path
        row = rows[lines[path] - 1]
        last = path[-1]
        if isinstance(last, str):                # the key (or its table header) is there
            assert last in row, (path, row)


def test_line_of_falls_back_to_the_longest_known_prefix():
    lines = key_lines("[plan]\ngrid = 3\n")
    assert line_of(lines, ("plan", "grid")) == 2
    assert line_of(lines, ("plan", "missing")) == 1
    assert line_of(lines, ("nothing",)) is None
