"""Reading the project's TOML files (parameter sets, scenarios): built-in by name or a user's path.

One place turns a missing file, unreadable bytes or invalid TOML into a one-sentence
:class:`~twin.core.errors.UserError`, and checks the numbers of a table the same way for every kind of file.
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


def number(d: dict, key: str, where: str, default=None, positive: bool = False) -> float:
    """``d[key]`` as a finite float (``default`` when absent; required when ``default`` is None).

    Raises
    ------
    UserError
        Naming ``where`` and ``key`` for a missing, non-numeric, non-finite or (with ``positive``)
        non-positive value.
    """
    if key not in d:
        if default is None:
            raise UserError(f"{where}: missing field '{key}'.")
        return float(default)
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise UserError(f"{where}: field '{key}' must be a finite number, got {v!r}.")
    if positive and v <= 0:
        raise UserError(f"{where}: field '{key}' must be positive, got {v!r}.")
    return float(v)
