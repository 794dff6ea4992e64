"""What the plotting modules share: the bond colours and a new axes where none is given."""

from __future__ import annotations

from ..network import MATRIX, SACRIFICIAL

COLORS = {SACRIFICIAL: "tab:red", MATRIX: "tab:blue"}


def _axes(ax):
    """``ax``, or the axes of a new 6 x 6 inch figure (matplotlib imported only here)."""
    if ax is None:
        import matplotlib.pyplot as plt
        _, ax = plt.subplots(figsize=(6, 6))
    return ax
