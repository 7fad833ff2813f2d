"""Figures written as PNG, atomically: a reader never finds half a file.

Viewer-free: without a display, matplotlib draws with its Agg backend.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from twin.files import written_atomically


def save_figure(fig, path: Path) -> None:
    """Write ``fig`` to ``path`` through a temporary file, then close it."""
    try:
        with written_atomically(path) as partial:
            fig.savefig(partial, dpi=120)
    finally:
        plt.close(fig)
