"""The MJCF files of the models package, and the spec edits the twin and its rotors share.

The checkout's top-level ``models/`` is the package ``twin.models`` (setup.py maps the directory; an
editable install maps it the same way), so a checkout, an editable install, a wheel and an sdist all
read it through :mod:`importlib.resources`. :func:`model_spec` hands MuJoCo the text of a file and of
every other MJCF file of the package as its includes (scene.xml includes aero.xml, the stand twin
attaches rotor.xml), so no file path is needed at all. Both :mod:`twin.plants.mujoco_plant` and
:mod:`twin.plants.rotor_model` build on it, which is why it is a module of its own.
"""

from __future__ import annotations

import functools
from importlib import resources

import mujoco
import numpy as np

#: The package holding aero.xml and scene.xml: the checkout's models/ (setup.py, docs/packaging.md).
MODELS_PACKAGE = "twin.models"


@functools.lru_cache(maxsize=1)
def _model_sources() -> tuple[tuple[str, bytes], ...]:
    root = resources.files(MODELS_PACKAGE)
    return tuple(sorted((f.name, f.read_bytes()) for f in root.iterdir() if f.is_file() and f.name.endswith(".xml")))


def model_files() -> dict[str, bytes]:
    """The MJCF files of the models package by name (``aero.xml``, ``scene.xml``, ...), as bytes.

    Read once per process through :mod:`importlib.resources` from the package ``twin.models``.
    """
    return dict(_model_sources())


def model_spec(name: str = "aero.xml") -> mujoco.MjSpec:
    """A fresh spec of one MJCF file of the models package, its ``<include>`` files taken from the package.

    Raises
    ------
    FileNotFoundError
        If the package has no such file (an installation fault, not a user error).
    """
    files = model_files()
    if name not in files:
        raise FileNotFoundError(f"{name} is not in the package {MODELS_PACKAGE} (it holds {', '.join(files) or 'nothing'}).")
    return mujoco.MjSpec.from_string(files[name].decode(), include=files)


# -- spec edits --------------------------------------------------------------------------------------
def set_linear(joint, attribute: str, value: float) -> None:
    """Set a joint's linear damping or stiffness coefficient, the higher-order ones to zero.

    MuJoCo 3 stores these as scalars; MuJoCo 4 as polynomial coefficients whose first entry is
    the linear one.
    """
    current = getattr(joint, attribute)
    if np.ndim(current):
        new = np.zeros(np.shape(current))
        new[0] = value
        setattr(joint, attribute, new)
    else:
        setattr(joint, attribute, value)
