"""The fitted model written as a standalone MJCF that loads like any rig model."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from twin import models
from twin.identify.parameters import model_params


def write_model(
    model: str | Path, values: dict[str, float], out: Path, sources: Sequence[str]
) -> Path:
    """The fitted model as a standalone MJCF at ``out`` (``twin.models.write_variant``): the
    fitted values (the θ offset as the model's custom numeric, see ``twin.models``), where they
    came from as its custom text."""
    note = (
        f"fitted by twin.identify on {time.strftime('%Y-%m-%d')} from {Path(str(model)).stem} "
        f"and {', '.join(Path(s).name for s in sources)}"
    )
    return models.write_variant(model, model_params(model, values), out, note)
