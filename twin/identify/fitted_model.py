"""The fitted model written as a standalone MJCF that loads like any rig model."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from twin import models
from twin.files import write_text_atomically
from twin.identify.parameters import model_params


def write_model(
    model: str | Path, values: dict[str, float], out: Path, sources: Sequence[str]
) -> Path:
    """The fitted model as a standalone MJCF at ``out`` (through MjSpec), loadable by
    ``twin.models.load``: the fitted values (the θ offset as the model's custom numeric, see
    ``twin.models``), where they came from as a custom text."""
    model_spec = models.spec(model, **model_params(model, values))
    model_spec.modelname = out.stem
    note = model_spec.text("identification") or model_spec.add_text()
    note.name = "identification"
    note.data = (
        f"fitted by twin.identify on {time.strftime('%Y-%m-%d')} from {Path(str(model)).stem} "
        f"and {', '.join(Path(s).name for s in sources)}"
    )
    model_spec.compile()  # a model that does not compile is not written
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(out, model_spec.to_xml())
    models.load(out)  # and it loads like any rig model
    return out
