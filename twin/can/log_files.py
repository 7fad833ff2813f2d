"""A CAN log opened for python-can's readers, and whether it was cut short or is corrupt.

A rig's logger killed mid-write (a power cut, a full disk) leaves a log without its end: a BLF
whose header was never completed (python-can and Vector's loggers write it on closing), which
is shorter than its header says, or which ends inside an object (its last container); an ASC
without its closing ``End TriggerBlock``; a text log whose last line is half written.
python-can's readers pass over some of these silently and fail on others, each in its own way.
``open_log`` hands out the reader; an error the reader raises at the cut ends the read, the
frames before it kept (``at_cut``); anywhere else it is corruption. Once read,
``truncation`` says whether, and by how much, the log was cut short. A text log whose last
line only lacks its newline is complete, unless it is an ASC line ending in one hex digit:
python-can's ASC reader takes a line cut between the two digits of its last data byte as a
whole frame with a wrong last byte (``… 4C B`` as 0x0B); its TRC reader refuses such a line.
"""

from __future__ import annotations

import contextlib
import logging
import string
import struct
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import can
from can.io import blf
from can.io.generic import TextIOMessageReader
from can.io.player import MESSAGE_READERS

from twin.cli import InputError
from twin.recorded_run import Truncation

_ASC_END = b"end triggerblock"


class RecordingError(InputError):
    """A log that cannot be read as a recording: names the file and says what was found."""


def format_name(path: Path) -> str:
    """The log's format as its messages name it: BLF, ASC, LOG (candump), TRC, CSV."""
    return path.suffix.lstrip(".").upper()


class LogFile:
    """A log in a format whose cut is not looked for here (MF4, SQLite, gzipped): read as
    python-can reads it; the base of the formats whose cut is."""

    def __init__(self, path: Path):
        self.path = path
        self.reader = can.LogReader(path)

    def at_cut(self) -> bool:
        """Whether the reader's error came from where the file was cut (not known here)."""
        return False

    def from_cut(self, message: can.Message) -> bool:
        """Whether ``message`` came from the incomplete end of the file (held back until
        ``truncation`` says whether it is whole)."""
        return False

    def truncation(
        self,
        frames_read: int,
        last_s: float | None,
        held: list[can.Message],
        failed: bool,
        whole: Callable[[can.Message], bool],
    ) -> tuple[Truncation | None, list[can.Message]]:
        """The log's truncation after reading ``frames_read`` frames (the last at ``last_s``;
        ``failed``: the reader failed at the cut), and which of the ``held`` frames (checked
        with ``whole``) are whole."""
        return None, held


class BlfFile(LogFile):
    """A BLF: its header (size, object count, stop time, written on closing) and where its last
    complete top-level object ends, found by walking the objects' headers."""

    def __init__(self, path: Path):
        self.path = path
        self.size = path.stat().st_size
        self._file = path.open("rb")
        try:
            self.reader = can.BLFReader(self._file)
        except BaseException:
            self._file.close()
            raise
        with path.open("rb") as f:
            self.header_size = blf.FILE_HEADER_STRUCT.unpack(f.read(blf.FILE_HEADER_STRUCT.size))[1]
        self.complete_end, self.ends_inside = self._walk()

    def _walk(self) -> tuple[int, bool]:
        """(end of the last complete object, whether the file ends inside the next one); a
        malformed object header ends the walk there (corruption, which the reader meets)."""
        base = blf.OBJ_HEADER_BASE_STRUCT
        position = self.header_size
        with self.path.open("rb") as f:
            while True:
                f.seek(position)
                head = f.read(base.size)
                if not head:
                    return position, False
                if len(head) < base.size:
                    return position, True
                signature, _, _, size, _ = base.unpack(head)
                if signature != b"LOBJ" or size < base.size:
                    return position, False
                end = position + size + size % 4  # python-can's readers skip size % 4 bytes
                if end > self.size:
                    return position, True
                position = end

    def at_cut(self) -> bool:
        return self.ends_inside and self._file.tell() > self.complete_end

    def truncation(self, frames_read, last_s, held, failed, whole):
        announced, objects = self.reader.file_size, self.reader.object_count
        stop_s = self.reader.stop_timestamp
        evidence, missing = [], {}
        if announced <= self.header_size < self.size:
            evidence.append("its header was never completed (the logger did not close it)")
        elif announced > self.size:
            evidence.append(
                f"it is {announced - self.size} bytes shorter than the {announced} its header "
                "announces"
            )
            missing["missing_bytes"] = announced - self.size
            missing["missing_frames"] = max(objects - frames_read, 0)
            if stop_s > 0 and last_s is not None and stop_s >= last_s:
                missing["missing_s"] = stop_s - last_s
        partial = self.size - self.complete_end if self.ends_inside else 0
        if partial:
            evidence.append(
                f"it ends inside an object (its last {partial} bytes, read as far as they go)"
            )
        if not evidence:
            return None, held
        return Truncation(tuple(evidence), partial_bytes=partial, **missing), held


class _Lines:
    """A text log's lines for python-can's reader; the last line, if it lacks its newline, is
    handed out with one (a reader sees a whole line) and noted, to judge whether it is whole."""

    def __init__(self, file):
        self._file = file
        self.last_line: str | None = None  # the last line without its newline, once handed out

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        line = next(self._file)
        if line.endswith("\n"):
            return line
        self.last_line = line
        return line + "\n"

    def __getattr__(self, name: str):
        return getattr(self._file, name)


class TextFile(LogFile):
    """A text log (ASC, candump ``.log``, TRC, CSV), read line by line."""

    def __init__(self, path: Path, reader_type: type):
        self.path = path
        self.lines = _Lines(path.open(encoding="utf-8"))
        try:
            self.reader = reader_type(self.lines)
        except BaseException:
            self.lines.close()
            raise

    def at_cut(self) -> bool:
        return self.lines.last_line is not None

    def from_cut(self, message: can.Message) -> bool:
        return self.lines.last_line is not None

    def truncation(self, frames_read, last_s, held, failed, whole):
        last = self.lines.last_line
        evidence, partial = [], 0
        asc = self.path.suffix.lower() == ".asc"
        half_byte = asc and _ends_in_half_byte(last)
        if last is not None and (half_byte or not _whole_line(last, held, failed, whole)):
            partial, held = len(last.encode()), []
            evidence.append(f"its last line is half written ({partial} bytes)")
        if asc and not self._ends_trigger_block():
            evidence.append("it has no closing 'End TriggerBlock'")
        return (Truncation(tuple(evidence), partial_bytes=partial) if evidence else None), held

    def _ends_trigger_block(self) -> bool:
        with self.path.open("rb") as f:
            f.seek(max(self.path.stat().st_size - 256, 0))
            lines = f.read().rstrip().lower().splitlines()
        return bool(lines) and lines[-1].strip() == _ASC_END


class Frames:
    """The frames of a log as python-can reads them, up to the cut of a log cut short; once
    iterated, ``truncation`` says whether it was (None: complete). ``lengths`` (identifier →
    data length) tells a frame of the log's protocol cut short on a last line whose format
    does not say its length (candump)."""

    def __init__(self, log: LogFile, lengths: Mapping[int, int] | None = None):
        self.log, self.lengths = log, lengths or {}
        self.truncation: Truncation | None = None

    def __iter__(self) -> Iterator[can.Message]:
        held, count, last_s, failed = [], 0, None, False
        messages = iter(self.log.reader)
        while True:
            try:
                message = next(messages)
            except StopIteration:
                break
            except Exception as error:  # each python-can reader fails in its own way
                if not self.log.at_cut():
                    path = self.log.path
                    raise RecordingError(
                        f"{path}: corrupt {format_name(path)} log after {count} frames "
                        f"({type(error).__name__}: {error})"
                    ) from error
                failed = True
                break
            if self.log.from_cut(message):
                held.append(message)
                continue
            count, last_s = count + 1, message.timestamp
            yield message
        self.truncation, whole = self.log.truncation(count, last_s, held, failed, self._whole)
        yield from whole

    def _whole(self, message: can.Message) -> bool:
        if message.is_remote_frame or message.is_error_frame:
            return True
        wanted = self.lengths.get(message.arbitration_id, 0) if not message.is_extended_id else 0
        return len(message.data) >= max(message.dlc, wanted)


class WarningCounter(logging.Handler):
    """Counts python-can's warnings about lines or objects its readers skip."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1


def _whole_line(line: str, frames: list[can.Message], failed: bool, whole) -> bool:
    """Whether a last line without its newline is whole: its reader took it, and it gave whole
    frames, or it is a line that gives none (blank, a comment, the ASC's closing line). A line
    a reader passes over with a warning gives no frame: it is not whole."""
    if failed:
        return False
    if frames:
        return all(whole(frame) for frame in frames)
    text = line.strip()
    return not text or text.startswith((";", "//")) or text.lower() == _ASC_END.decode()


def _ends_in_half_byte(line: str | None) -> bool:
    """Whether ``line`` ends in a single hex digit: the first of a data byte's two."""
    tokens = (line or "").split()
    return bool(tokens) and len(tokens[-1]) == 1 and tokens[-1] in string.hexdigits


@contextlib.contextmanager
def open_log(path: Path) -> Iterator[tuple[LogFile, WarningCounter]]:
    """The log at ``path`` opened for python-can's reader of its suffix, and the count of that
    reader's warnings; RecordingError for a file that is missing, empty or not a log."""
    if path.is_dir():
        raise RecordingError(f"{path}: a folder, not a CAN log")
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    if not path.stat().st_size:
        raise RecordingError(f"{path}: empty file (0 bytes)")
    warnings = WarningCounter()
    logger = logging.getLogger("can")
    logger.addHandler(warnings)
    try:
        try:
            log = _opened(path)
        except Exception as error:  # unknown suffix, or a header that is not one
            raise RecordingError(
                f"{path}: not a readable CAN log ({type(error).__name__}: {error})"
            ) from error
        try:
            yield log, warnings
        finally:
            with contextlib.suppress(OSError, ValueError, struct.error):
                log.reader.stop()
    finally:
        logger.removeHandler(warnings)


def _opened(path: Path) -> LogFile:
    reader_type = MESSAGE_READERS.get(path.suffix.lower())
    if reader_type is can.BLFReader:
        return BlfFile(path)
    if reader_type is not None and issubclass(reader_type, TextIOMessageReader):
        return TextFile(path, reader_type)
    return LogFile(path)
