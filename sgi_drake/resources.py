"""Where the shipped models, scenarios and schemas are, installed or in a checkout.

A wheel carries ``models/`` and ``diagrams/`` as ``sgi_drake/data/models`` and
``sgi_drake/data/diagrams`` (``pyproject.toml``); an editable install (a checkout) reads them
from the repository's top level.
"""

from __future__ import annotations

import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """The shipped folder ``name`` (``models`` or ``diagrams``)."""
    packaged = _PACKAGE / "data" / name
    return packaged if packaged.is_dir() else _PACKAGE.parent / name


def diagrams_dir() -> Path:
    """The shipped scenarios (``cylinder.yaml``, ``sphere.yaml``)."""
    return data_dir("diagrams")


def schemas_dir() -> Path:
    """The JSON Schemas of the outputs (``*.schema.json``)."""
    return _PACKAGE / "schemas"


def models_dir() -> Path:
    """The folder holding ``package.xml`` of the ``sgi_drake`` model package (or the
    SGI_DRAKE_MODELS environment variable's)."""
    override = os.environ.get("SGI_DRAKE_MODELS")
    path = Path(override) if override else data_dir("models")
    if not (path / "package.xml").is_file():
        raise FileNotFoundError(
            f"sgi_drake models not found: {path / 'package.xml'} is missing "
            "(reinstall sgi-drake, or set SGI_DRAKE_MODELS to a models/ folder)"
        )
    return path


def make_parser(plant):
    """A ``Parser`` for ``plant`` that resolves ``package://sgi_drake`` locally."""
    from pydrake.multibody.parsing import Parser

    parser = Parser(plant)
    parser.package_map().Add("sgi_drake", str(models_dir()))
    return parser
