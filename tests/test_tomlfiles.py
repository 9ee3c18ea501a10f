"""The one TOML schema helper: each check refuses in one sentence, in the file grammar or the dotted one."""

from __future__ import annotations

import math

import pytest

from twin.core import tomlfiles as tf
from twin.core.errors import UserError


def _says(fn, *args, **kw) -> str:
    with pytest.raises(UserError) as exc:
        fn(*args, **kw)
    assert "\n" not in str(exc.value)
    return str(exc.value)


def test_table_names_the_table_and_the_key_in_both_grammars():
    doc = {"realism": {"seed": 1, "colour": 2}, "top": 3}
    assert _says(tf.table, doc, "f.toml", ["seed"], key="realism") == \
        "f.toml: unknown field 'realism.colour' (known: seed)."
    assert _says(tf.table, doc, "f.toml", ["realism"], what="top-level key") == \
        "f.toml: unknown top-level key 'top' (known: realism)."
    assert _says(tf.table, doc, "f.toml", None, key="top") == "f.toml: 'top' must be a table."
    assert _says(tf.table, {}, "f.toml", None, key="values", required="with the parameters m") == \
        "f.toml: missing table [values] with the parameters m."
    assert _says(tf.table, doc["realism"], "f.toml [pid]", ("seed",), dotted=True) == \
        "f.toml [pid].colour is not a known field (known: seed)."
    assert _says(tf.table, [1], "f.toml [pid]", ("seed",), dotted=True) == "f.toml [pid] must be a table, got list."
    assert tf.table({"a": {}}, "f.toml", ["x"], key="missing") == {}


def test_values_are_checked_and_converted():
    d = {"x": 2, "b": True, "s": "t", "n": math.nan, "p": [1, 2], "i": 3}
    assert tf.number(d, "x", "w") == 2.0 and isinstance(tf.number(d, "x", "w"), float)
    assert tf.number(d, "absent", "w", 1.5) == 1.5
    assert _says(tf.number, d, "absent", "w") == "w: missing field 'absent'."
    assert _says(tf.number, d, "b", "w") == "w: field 'b' must be a finite number, got True."
    assert _says(tf.number, d, "n", "w") == "w: field 'n' must be a finite number, got nan."
    assert math.isnan(tf.number(d, "n", "w", finite=False))
    assert _says(tf.number, d, "s", "w", 0.0, finite=False, unit="kg", path="values") == \
        "w: field 'values.s' must be a number in kg, got str 't'."
    assert _says(tf.number, d, "s", "w.t", 0.0, finite=False, dotted=True) == "w.t.s must be a number, got str 't'."
    assert _says(tf.number, {"x": 0}, "x", "w", positive=True) == "w: field 'x' must be positive, got 0."
    assert tf.pair(d, "p", "w", None, "two numbers") == (1.0, 2.0)
    assert _says(tf.pair, {"p": [1]}, "p", "w", None, "two numbers") == "w: field 'p' must be two numbers, got [1]."
    assert _says(tf.numbers, [1.0, -1.0], 2, "w.z", "two positive numbers", positive=True) == \
        "w.z must be two positive numbers, got [1.0, -1.0]."
    assert _says(tf.numbers, (1.0, 2.0), 2, "w.z", "two", lists_only=True) == "w.z must be two, got (1.0, 2.0)."
    assert tf.integer(d, "i", "w", 0, minimum=1) == 3
    assert _says(tf.integer, {"i": -1}, "i", "w", 0, minimum=0, path="realism") == \
        "w: field 'realism.i' must be a non-negative integer, got -1."
    assert _says(tf.integer, {"i": True}, "i", "w", 0) == "w: field 'i' must be an integer, got True."
    assert tf.flag({}, "f", "w", True) is True
    assert _says(tf.flag, {"f": 1}, "f", "w.t", False, dotted=True) == "w.t.f must be true or false, got 1."
    assert tf.text(d, "s", "w") == "t"
    assert _says(tf.text, d, "x", "w", choices=("a", "b"), dotted=True) == "w.x must be a string, one of a, b."
