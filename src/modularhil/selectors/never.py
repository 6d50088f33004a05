"""NeverQuery: the fully autonomous baseline."""

from __future__ import annotations

from modularhil.selectors.base import ModuleSelector
from modularhil.view import SelectionView


class NeverQuery(ModuleSelector):
    """Never asks anybody."""

    name = "never"

    def select(self, view: SelectionView) -> int | None:
        return None
