"""Figures written as PNG, atomically: a reader never finds half a file.

Viewer-free: without a display, matplotlib draws with its Agg backend.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib.pyplot as plt


def save_figure(fig, path: Path) -> None:
    """Write ``fig`` to ``path`` through a temporary file, then close it."""
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    fig.savefig(partial, dpi=120)
    plt.close(fig)
    os.replace(partial, path)
