"""Repeated link events, logged as one line a minute per kind rather than one per frame.

On a bad bus the same event (a frame failing its E2E check, a weight set rejected) comes by
the thousand. A node ``note``s each one by kind: the first of a kind is logged at once, the
later ones at most once per ``period_s`` of the node's clock, as the last one's message with
how many there were since the previous line. The node counts them itself (its ``counters``),
for the run's metrics and its /can series.
"""

from __future__ import annotations

import logging
import math


class EventLog:
    """Rate-limited warnings of one node (``node``: "DSP", "ECD") on ``logger``."""

    def __init__(self, logger: logging.Logger, node: str, period_s: float = 60.0):
        self.logger, self.node, self.period_s = logger, node, period_s
        self._since: dict[str, int] = {}  # events of a kind since its last line
        self._last_s: dict[str, float] = {}  # when its last line was written

    def note(self, kind: str, message: str, now_s: float) -> None:
        """One event of ``kind`` at ``now_s``; logged if its kind's last line is a period old."""
        since = self._since[kind] = self._since.get(kind, 0) + 1
        last_s = self._last_s.get(kind, -math.inf)
        if now_s - last_s < self.period_s:
            return
        if since == 1:
            self.logger.warning("%s: %s", self.node, message)
        else:
            self.logger.warning(
                "%s: %s (%d times %s in the last %.0f s)",
                self.node,
                message,
                since,
                kind,
                now_s - last_s,
            )
        self._since[kind], self._last_s[kind] = 0, now_s

    def get_state(self) -> dict:
        return {"since": dict(self._since), "last_s": dict(self._last_s)}

    def set_state(self, state: dict) -> None:
        self._since, self._last_s = dict(state["since"]), dict(state["last_s"])
