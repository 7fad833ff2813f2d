"""An identification experiment over the protocol: the ECD streams a speed-command script.

    python -m twin.can.excite [--interface socketcan] [--channel can0] [--out RUN.blf]
        [--excitation FIELD=VALUE ...]

In excite mode (``Mode.EXCITE``) the DSP applies the ECD's ``EcdCommand`` instead of an
actor, through its safeguards and clipping, so that any experiment runs without an actor and
without a change to the DSP's program. ``Exciter`` is the ECD's side: for each DspMeasured it
receives (step k; once a step, as the DSP repeats its step frames) it sends the script's next
command (the DSP applies it in step k+1), and it keeps EcdHeartbeat and EcdMode going:
excite while the script lasts, stop after it. A lost DspMeasured delays the rest of the
script by a step; the DSP records what it applied, which is what a replay uses.

``Exciter`` runs on any python-can bus: the emulated DSP's (``eval.make_recording``) or the
rig's. The CLI plays ``twin.excitation.Excitation`` (speed pulses and a chirp with the pole
hanging, then a free decay) on a real bus in real time, logs every frame (its own too) to
the BLF file, and writes the JSON beside it; ``twin.identify`` then fits the twin to it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

from twin import overrides
from twin.can import protocol
from twin.can.bus_log import metadata_path
from twin.can.protocol import FrameError, Mode
from twin.cli import InputError, command_line, user_errors_reported
from twin.config import ControlConfig
from twin.excitation import Excitation
from twin.files import (
    RECORDINGS_DIR,
    timestamped_output,
    write_text_atomically,
    written_atomically,
)

_MEASURED_ID = protocol.DATABASE.get_message_by_name("DspMeasured").frame_id
#: Without a DspMeasured for this long the CLI gives up: no DSP on the bus.
SILENCE_TIMEOUT_S = 1.0


class Exciter:
    """Plays ``commands_m_s`` (v* per control step) to the DSP in excite mode; ``tap`` sees
    every frame received (e.g. a ``can.Logger``)."""

    def __init__(
        self,
        bus: can.BusABC,
        commands_m_s: np.ndarray,
        tap: Callable[[can.Message], None] | None = None,
    ):
        self.bus, self.tap = bus, tap
        self.commands_m_s = np.asarray(commands_m_s, dtype=np.float64)
        self.sent = 0  # commands sent so far
        self.last_measured_s: float | None = None  # when the last DspMeasured arrived
        self._answered: tuple[int, int] | None = None  # (Boot, Step) of the last one answered
        self._status = protocol.EcdStatus()
        self._counter = 0

    @property
    def done(self) -> bool:
        return self.sent >= len(self.commands_m_s)

    @property
    def mode(self) -> Mode:
        return Mode.STOP if self.done else Mode.EXCITE

    def poll(self, now_s: float) -> None:
        """Answer each step's DspMeasured that arrived with the next command (a repeat of the
        step answered last is not answered again); the status frames."""
        while (frame := self.bus.recv(0.0)) is not None:
            if self.tap is not None:
                self.tap(frame)
            if frame.arbitration_id != _MEASURED_ID or frame.is_extended_id:
                continue
            try:
                _, measured = protocol.decode(frame)
            except FrameError:
                continue
            self.last_measured_s = now_s
            step = (measured["Boot"], measured["Step"])
            if not self.done and step != self._answered:
                self._answered = step
                signals = {"Counter": self._counter, "VStar": self.commands_m_s[self.sent]}
                self.bus.send(protocol.encode("EcdCommand", signals))
                self._counter = (self._counter + 1) % 16
                self.sent += 1
        for frame in self._status.frames(now_s, self.mode, 0.0, 0):
            self.bus.send(frame)


def run(
    bus: can.BusABC,
    commands_m_s: np.ndarray,
    tap: Callable[[can.Message], None] | None = None,
    poll_period_s: float = 0.002,
    clock: Callable[[], float] = time.monotonic,
) -> Exciter:
    """Play the script against the DSP on ``bus`` in real time, then command stop. Raises
    TimeoutError if the DSP sends no DspMeasured for ``SILENCE_TIMEOUT_S``."""
    exciter = Exciter(bus, commands_m_s, tap)
    started_s = clock()
    while not exciter.done:
        now_s = clock()
        exciter.poll(now_s)
        heard_s = exciter.last_measured_s if exciter.last_measured_s is not None else started_s
        if now_s - heard_s > SILENCE_TIMEOUT_S:
            raise TimeoutError(
                f"no DspMeasured on the bus for {SILENCE_TIMEOUT_S} s after {exciter.sent} of "
                f"{len(commands_m_s)} commands: is the DSP running, and is this its bus?"
            )
        time.sleep(poll_period_s)
    for _ in range(3):  # the stop mode out, the last steps' frames in
        exciter.poll(clock())
        time.sleep(0.1)
    return exciter


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(
        prog="python -m twin.can.excite",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--interface", default="socketcan", help="python-can interface")
    parser.add_argument("--channel", default="can0", help="python-can channel")
    parser.add_argument("--out", type=Path, help="BLF file (default logs/recordings/excite-…)")
    overrides.add_option(parser, "--excitation", Excitation, {}, "chirp_s=20")
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        out = _excite(args, argv)
    return out


def _excite(args: argparse.Namespace, argv: list[str] | None) -> Path:
    """Play the excitation on the bus the arguments name; the BLF and its JSON written."""
    try:
        excitation = Excitation(**dict(args.excitation))
    except ValueError as error:
        raise InputError(f"--excitation: {error}") from None
    commands_m_s = excitation.commands(ControlConfig().dt_s)
    out = args.out or timestamped_output("excite", suffix=".blf", under=RECORDINGS_DIR)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        bus = can.Bus(interface=args.interface, channel=args.channel, receive_own_messages=True)
    except (can.CanError, OSError, ValueError) as error:
        raise InputError(
            f"cannot open the {args.interface} bus {args.channel!r}: {error}"
        ) from None
    print(f"excitation of {len(commands_m_s) * ControlConfig().dt_s:g} s on {args.channel}")
    with bus, written_atomically(out) as partial:
        logger = can.Logger(partial)
        try:
            exciter = run(bus, commands_m_s, tap=logger.on_message_received)
        finally:
            logger.stop()
    metadata = {
        "synthetic": args.interface == "virtual",  # a virtual bus has only emulated DSPs
        "made_by": command_line("twin.can.excite", argv),
        "experiment": "identification",
        "excitation": dataclasses.asdict(excitation),
        "interface": args.interface,
        "channel": args.channel,
        "commands_sent": exciter.sent,
    }
    write_text_atomically(metadata_path(out), json.dumps(metadata, indent=1))
    print(f"{out}: {exciter.sent} commands sent")
    return out


if __name__ == "__main__":
    main()
