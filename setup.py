"""The package layout for setuptools; the metadata is in pyproject.toml (docs/packaging.md).

The one thing pyproject.toml cannot say: the checkout's top-level ``models/`` (the MJCF files, kept
where the repository's layout wants them) is installed as the package ``twin.models``, so the code
reads the model files through importlib.resources alike from a checkout's editable install, an sdist
or a wheel, never through a path relative to the checkout. Every other directory under ``twin/`` and
``controllers/`` is a package (or a namespace package of data files) found as usual; MANIFEST.in
brings every file in them into the sdist, and so into the wheel.
"""

from setuptools import find_namespace_packages, setup

setup(
    packages=find_namespace_packages(include=["twin", "twin.*", "controllers", "controllers.*"],
                                     exclude=["*.__pycache__", "*._build"]) + ["twin.models"],
    package_dir={"twin.models": "models"},
)
