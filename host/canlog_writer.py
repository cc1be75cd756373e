"""Writing frames to a python-can log writer with a time stamp and direction of the host's choosing.

:class:`FrameLog` hands each frame to the python-can writer of the file (candump ``.log``, ``.asc``,
``.blf``). For python-can's candump writer (:class:`can.CanutilsLogWriter`) and a classic data frame
it writes the line itself, the same bytes as the writer's ``on_message_received`` (time-stamp clamp,
channel name, id width, ``R``/``T``), without building a second :class:`can.Message` per frame;
``tests/test_lockstep_canlog.py`` compares the two on every kind of frame. Any other frame or format
goes through the writer.
"""

from __future__ import annotations

import can


def _candump_channel(channel: object) -> str:
    """The channel as CanutilsLogWriter writes it (an int or a digit string becomes ``can<N>``)."""
    if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
        return f"can{channel}"
    return str(channel)


_DIRECTION = {True: " R\n", False: " T\n"}


class FrameLog:
    """Frames to ``writer`` (a python-can writer), each stamped ``timestamp`` and on ``channel``."""

    def __init__(self, writer: can.Listener, channel: str) -> None:
        self.writer = writer
        self.channel = channel
        self._candump = type(writer) is can.CanutilsLogWriter
        self._channel_text = _candump_channel(channel)
        self._heads: dict[tuple[int, bool], str] = {}
        self.written = 0
        """Frames written so far (what a run's meta file reports)."""

    def write(self, msg: can.Message, timestamp: float, is_rx: bool) -> None:
        """Log ``msg`` (its id, flags, DLC and data) as received (``is_rx``) or sent at ``timestamp``."""
        if self._candump and not (msg.is_error_frame or msg.is_remote_frame or msg.is_fd):
            w = self.writer
            if w.last_timestamp is None:  # the writer's rule: no line earlier than the first one
                w.last_timestamp = timestamp or 0.0
            if timestamp < w.last_timestamp:
                timestamp = w.last_timestamp
            key = (msg.arbitration_id, msg.is_extended_id)
            head = self._heads.get(key)
            if head is None:  # ") <channel> <id>#", once per id
                fid = msg.arbitration_id
                ident = f"{fid:08X}" if msg.is_extended_id else f"{fid:03X}"
                head = self._heads[key] = f") {self._channel_text} {ident}#"
            line = f"({timestamp:f}{head}{msg.data.hex().upper()}{_DIRECTION[is_rx]}"
            # counted first, then written with nothing in between that lets a signal handler run: a
            # SIGINT/SIGTERM arriving during the write raises right after it returns (CPython runs handlers
            # after a call completes), so an interrupted run's count and its file always agree
            self.written += 1
            try:
                w.file.write(line)
            except OSError:
                self.written -= 1
                raise
            return
        self.writer.on_message_received(
            can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                        is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, dlc=msg.dlc,
                        data=msg.data, is_rx=is_rx, channel=self.channel))
        self.written += 1

    def stop(self) -> None:
        self.writer.stop()
