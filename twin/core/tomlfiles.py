"""Reading the project's TOML files (parameter sets, scenarios, controller tables): the one schema helper.

One place turns a missing file, unreadable bytes or invalid TOML into a one-sentence
:class:`~twin.core.errors.UserError` (:func:`read_document`), and one set of checks reads the values
of a table for every kind of file: :func:`table` (a table and its known keys), :func:`number`,
:func:`numbers` and :func:`pair`, :func:`integer`, :func:`flag`, :func:`text`.

How a sentence names the place. ``where`` says where the value is, in one of two grammars, the
same for every check:

* a file and a field (the default): ``where`` is the file (``case1.toml``, ``built-in scenario
  'case1'``) and the field is quoted after it with its dotted ``path`` in the document:
  ``case1.toml: field 'realism.seed' must be a non-negative integer, got -1.``
* a dotted path (``dotted=True``, the controllers' configuration tables): ``where`` is the table's
  own dotted name and the field follows it: ``case1.toml [learning].pitch.k1_0 must be a number, got str 'x'.``
  A configuration is built from a scenario's table or in code, so its checks name it as a path
  that reads the same in both.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

from twin.core.errors import UserError


def read_document(name_or_path, builtin: tuple[str, ...], folder: str, kind: str) -> tuple[dict, str, str]:
    """The parsed document for a built-in name (``twin/<folder>/<name>.toml``) or a file path.

    Parameters
    ----------
    name_or_path : str or Path
    builtin : tuple of str
        The names shipped with the package.
    folder : str
        Package folder of the built-in files.
    kind : str
        What the file is, for messages ("parameter set", "scenario").

    Returns
    -------
    doc : dict
    where : str
        How messages name the source (the path, or "built-in scenario 'case1'").
    name : str
        The built-in name or the file's stem.
    """
    s = str(name_or_path)
    if s in builtin:
        text = resources.files("twin").joinpath(*folder.split("/"), f"{s}.toml").read_text()
        return tomllib.loads(text), f"built-in {kind} '{s}'", s
    path = Path(s)
    if not path.is_file():
        raise UserError(f"{kind} '{s}' is neither a built-in ({', '.join(builtin)}) nor an existing file.")
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot be read ({exc}).") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: is not valid TOML ({exc}).") from None
    return doc, str(path), path.stem


def field_name(where: str, key: str, *, path: str = "", dotted: bool = False) -> str:
    """The subject of a sentence about field ``key`` (module docstring: the two grammars).

    >>> field_name("case1.toml", "seed", path="realism")
    "case1.toml: field 'realism.seed'"
    >>> field_name("learning.pitch", "k1_0", dotted=True)
    'learning.pitch.k1_0'
    """
    if dotted:
        return f"{where}.{key}"
    return f"{where}: field '{path + '.' if path else ''}{key}'"


def table(doc, where: str, known=None, *, key: str | None = None, dotted: bool = False,
          required: bool | str = False, what: str = "field", note: str = "", listing: str | None = None) -> dict:
    """A table checked to be one and to hold only ``known`` keys.

    Parameters
    ----------
    doc : object
        The table itself (``key`` None), or the document that holds it under ``key``.
    where : str
        The file, or (``dotted``) the table's dotted name.
    known : sequence of str, optional
        The keys allowed, listed in this order in the message; None checks the type only.
    key : str, optional
        The table's key in ``doc`` (file grammar only); a missing table is ``{}`` unless ``required``.
    dotted : bool
        Dotted-path grammar (module docstring).
    required : bool or str
        Refuse a missing table; a string is added to the sentence ("with the parameters ...").
    what : str
        What an unknown key is called ("field", "top-level key").
    note : str
        Added after the unknown key's name (" for kind 'chirp'").
    listing : str, optional
        Replaces ``known: a, b, c`` in the parentheses.

    Returns
    -------
    dict
        The table (``{}`` for a missing optional one).

    Raises
    ------
    UserError
        ``<where>: missing table [values].``, ``<where>: 'realism' must be a table.``,
        ``<where>: unknown field 'realism.x' (known: ...).``; dotted: ``<where> must be a table, got
        int.``, ``<where>.x is not a known field (known: ...).``
    """
    if key is None:
        t = doc
    else:
        if key not in doc and required:
            extra = f" {required}" if isinstance(required, str) else ""
            raise UserError(f"{where}: missing table [{key}]{extra}.")
        t = doc.get(key, {})
    if not isinstance(t, dict):
        if dotted:
            raise UserError(f"{where} must be a table, got {type(t).__name__}.")
        raise UserError(f"{where}: '{key}' must be a table." if key else f"{where}: must be a table.")
    if known is not None:
        listed = listing if listing is not None else f"known: {', '.join(known)}"
        for k in t:
            if k not in known:
                if dotted:
                    raise UserError(f"{where}.{k} is not a known field ({listed}).")
                name = f"{key}.{k}" if key else k
                raise UserError(f"{where}: unknown {what} '{name}'{note} ({listed}).")
    return t


def _is_number(v, finite: bool) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and (not finite or math.isfinite(v))


def number(d: dict, key: str, where: str, default=None, positive: bool = False, *, finite: bool = True,
           unit: str | None = None, hint: str | None = None, path: str = "", dotted: bool = False) -> float:
    """``d[key]`` as a float (``default`` when absent; required when ``default`` is None).

    Parameters
    ----------
    finite : bool
        Refuse NaN and infinities here (``must be a finite number``); False leaves them to the
        caller's own checks (``must be a number``).
    unit : str, optional
        Said in the sentence: ``must be a number in kg m^2``.
    hint : str, optional
        Said when the field is missing: ``missing field 'values.Jp' (pitch inertia, kg m^2).``
    path, dotted
        How the sentence names the field (:func:`field_name`).

    Raises
    ------
    UserError
        Naming ``where`` and ``key`` for a missing, non-numeric, (with ``finite``) non-finite or
        (with ``positive``) non-positive value.
    """
    name = field_name(where, key, path=path, dotted=dotted)
    if key not in d:
        if default is None:
            if dotted:
                raise UserError(f"{name} is missing.")
            raise UserError(f"{where}: missing field '{path + '.' if path else ''}{key}'"
                            f"{f' ({hint})' if hint else ''}.")
        return float(default)
    v = d[key]
    in_unit = f" in {unit}" if unit else ""
    if not _is_number(v, finite):
        if finite:
            raise UserError(f"{name} must be a finite number{in_unit}, got {v!r}.")
        raise UserError(f"{name} must be a number{in_unit}, got {type(v).__name__} {v!r}.")
    if positive and v <= 0:
        raise UserError(f"{name} must be positive, got {v!r}.")
    return float(v)


def check_number(v, name: str, what: str, *, finite: bool = True, minimum: float | None = None,
                 positive: bool = False) -> float:
    """The value ``v`` checked to be one number (not a bool), as a float.

    ``name`` is the sentence's subject (:func:`field_name`), ``what`` says in full what it must be
    (``"a positive number of seconds"``); ``finite``, ``minimum``, ``positive`` as :func:`numbers`.

    Raises
    ------
    UserError
        ``<name> must be <what>, got <v>.``
    """
    ok = _is_number(v, finite) and (minimum is None or v >= minimum) and (not positive or v > 0)
    if not ok:
        raise UserError(f"{name} must be {what}, got {v!r}.")
    return float(v)


def numbers(v, n: int, name: str, what: str, *, finite: bool = True, minimum: float | None = None,
            positive: bool = False, lists_only: bool = False) -> tuple[float, ...]:
    """The value ``v`` checked to be ``n`` numbers, as a tuple of floats.

    Parameters
    ----------
    v : object
        A list (or tuple, unless ``lists_only``) from a TOML table or from code.
    n : int
        How many numbers.
    name : str
        The sentence's subject (:func:`field_name`).
    what : str
        What they must be, said in full: ``"two positive finite numbers (pitch, yaw) in rad/s"``.
    finite, minimum, positive
        Refuse non-finite numbers, numbers below ``minimum``, numbers not above zero.

    Raises
    ------
    UserError
        ``<name> must be <what>, got <v>.``
    """
    listed = isinstance(v, list) or (isinstance(v, tuple) and not lists_only)
    ok = listed and len(v) == n and all(_is_number(x, finite) and (minimum is None or x >= minimum)
                                        and (not positive or x > 0) for x in v)
    if not ok:
        raise UserError(f"{name} must be {what}, got {v!r}.")
    return tuple(float(x) for x in v)


def pair(d: dict, key: str, where: str, default, what: str, *, finite: bool = True, path: str = "",
         dotted: bool = False, lists_only: bool = False) -> tuple[float, float]:
    """``d[key]`` checked to be two numbers (``default`` when absent, returned as given; required when None).

    ``what`` says in full what they must be (``"a pair of numbers [min, max]"``); see :func:`numbers`.
    """
    if key not in d and default is not None:
        return tuple(default)
    return numbers(d.get(key), 2, field_name(where, key, path=path, dotted=dotted), what, finite=finite,
                   lists_only=lists_only)


def integer(d: dict, key: str, where: str, default: int, *, minimum: int | None = None, path: str = "",
            dotted: bool = False) -> int:
    """``d[key]`` checked to be an integer (not a bool) of at least ``minimum``; ``default`` when absent.

    Raises
    ------
    UserError
        ``... must be an integer``, ``a non-negative integer`` (``minimum=0``) or ``a positive
        integer`` (``minimum=1``), ``got <v>.``
    """
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or (minimum is not None and v < minimum):
        kind = {None: "an integer", 0: "a non-negative integer", 1: "a positive integer"}.get(
            minimum, f"an integer of at least {minimum}")
        raise UserError(f"{field_name(where, key, path=path, dotted=dotted)} must be {kind}, got {v!r}.")
    return v


def flag(d: dict, key: str, where: str, default: bool, *, path: str = "", dotted: bool = False) -> bool:
    """``d[key]`` checked to be true or false; ``default`` when absent."""
    v = d.get(key, default)
    check_flag(v, field_name(where, key, path=path, dotted=dotted))
    return v


def check_flag(v, name: str) -> None:
    """Refuse a value that is not a bool: ``<name> must be true or false, got <v>.``"""
    if not isinstance(v, bool):
        raise UserError(f"{name} must be true or false, got {v!r}.")


def text(d: dict, key: str, where: str, default: str | None = None, *, choices=None, path: str = "",
         dotted: bool = False) -> str | None:
    """``d[key]`` checked to be a string; ``default`` when absent.

    ``choices`` are named in the sentence (``must be a string, one of a, b``), not checked here:
    the caller says what a wrong string means.
    """
    v = d.get(key, default)
    if key in d and not isinstance(v, str):
        one_of = f", one of {', '.join(choices)}" if choices else ""
        raise UserError(f"{field_name(where, key, path=path, dotted=dotted)} must be a string{one_of}.")
    return v
