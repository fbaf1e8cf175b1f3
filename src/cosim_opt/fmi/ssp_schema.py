"""The SSP standard's XML schemas, as FMPy ships them: an SSP file checked against its own."""
from __future__ import annotations

from typing import Any


def validate(root: Any, schema: str) -> None:
    """Raise the schema's own complaint when the lxml element `root` is not a valid `schema`
    (a file name of the SSP standard's, e.g. "SystemStructureParameterValues.xsd")."""
    from fmpy.ssp.ssd import validate_tree
    validate_tree(root, schema)
