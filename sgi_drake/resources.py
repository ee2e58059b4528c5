"""Where the shipped models, scenarios and schemas are, installed or in a checkout.

A wheel carries ``models/`` and ``diagrams/`` as ``sgi_drake/data/models`` and
``sgi_drake/data/diagrams`` (``pyproject.toml``); an editable install (a checkout) reads them
from the repository's top level.
"""

from __future__ import annotations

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
