"""The bus log of a ``--link can`` run: BLF parts split where the run's checkpoints are.

``bus.blf`` holds every frame up to the run's first checkpoint, ``bus-2.blf`` those from there
to the second, and so on; the last part ends with the final actor's deployment. Each part is
written whole (python-can's BLF writer, under a temporary name, renamed into place when its
checkpoint is taken, just before the checkpoint is written), with a JSON sidecar beside it
(twin.can.bus_log.metadata_path: ``bus.json``, ``bus-2.json``, ...), written first, that marks
it synthetic and says how it was made and which part it is. So the log up to a checkpoint is
always complete beside it, and a run resumed from a checkpoint writes the parts after it again.

Why parts: a BLF file cannot be cut back to a checkpoint once later frames are in it (its
objects go into compressed containers, its header counts them), and an interrupted run's log
runs on past its last checkpoint, so one part per run segment would repeat the frames the
resumed run sends again, and rewriting the whole log at each resume would copy it (~150 MB
for the default run). Splitting long recordings into files is also what loggers do
(python-can's rotating loggers).
"""

from __future__ import annotations

import contextlib
import json
import re
from pathlib import Path

import can

from twin.can.bus_log import metadata_path
from twin.files import write_text_atomically, written_atomically


def part_name(index: int) -> str:
    """The file of part ``index`` (1, 2, ...): bus.blf, bus-2.blf, ..."""
    return "bus.blf" if index == 1 else f"bus-{index}.blf"


class LogParts(can.Listener):
    """A python-can listener writing the frames into the parts in ``out`` (``start``);
    ``end_part`` completes the part so far, the next frame begins the next one.

    ``metadata`` goes into each part's sidecar, with ``files`` and ``part``; ``done`` is the
    number of parts already complete (those a resumed run keeps).
    """

    def __init__(self, metadata: dict, done: int = 0):
        self.metadata, self.done = metadata, done
        self.out: Path | None = None
        self._part: contextlib.ExitStack | None = None
        self._writer: can.Listener | None = None

    def start(self, out: Path) -> None:
        """Write into ``out``; the parts after the complete ones (what an interrupted run left
        there after its last checkpoint) are removed, to be written again."""
        self.out = out
        for path in out.glob("bus*.blf"):
            match = re.fullmatch(r"bus(?:-(\d+))?\.blf", path.name)
            if match and int(match[1] or 1) > self.done:
                path.unlink()
                metadata_path(path).unlink(missing_ok=True)

    def on_message_received(self, msg: can.Message) -> None:
        if self._writer is None:
            self._begin()
        self._writer.on_message_received(msg)

    def end_part(self) -> None:
        """The part so far complete, renamed into place (nothing if no frame came since)."""
        if self._part is not None:
            self._part.close()
            self._part = self._writer = None
            self.done += 1

    def abandon(self, error: BaseException) -> None:
        """The run failed: the part in progress is removed."""
        if self._part is not None:
            self._part.__exit__(type(error), error, error.__traceback__)
            self._part = self._writer = None

    def stop(self) -> None:
        self.end_part()

    def _begin(self) -> None:
        index = self.done + 1
        path = self.out / part_name(index)
        sidecar = self.metadata | {"files": [path.name], "part": index}
        write_text_atomically(metadata_path(path), json.dumps(sidecar, indent=1))
        part = contextlib.ExitStack()
        partial = part.enter_context(written_atomically(path))
        self._writer = can.Logger(partial)
        part.callback(self._writer.stop)  # before the rename
        self._part = part
