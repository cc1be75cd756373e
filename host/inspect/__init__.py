"""``pmsm-host inspect``: what a CAN log says about the bus and the drive, from the DBCs, in one pass.

Modules, one job each:

- :mod:`host.canlog_reader` (outside this package: analyze reads logs with it too): stream a log
  (candump ``.log`` parsed directly, other formats via python-can) as chunks;
- :mod:`.protocol`: databases, frame-id matching and the drive's protocol knowledge (E2E CRC, roles);
- :mod:`.signals`: vectorised signal decoding;
- :mod:`.stats`: streaming statistics and quantiles;
- :mod:`.timing`: periods against ``GenMsgCycleTime``;
- :mod:`.e2e`: CRC errors, repeated counters, counter gaps;
- :mod:`.busload`: worst-case and actual-stuffing frame lengths, load over a sliding window;
- :mod:`.timeline`: CiA 402 states, faults, emergencies, controller changes, parameter writes;
- :mod:`.latency`: command → effect latencies;
- :mod:`.drivefeed`: the drive's frames of a chunk turned into timeline and latency events, in log order;
- :mod:`.inspector`: the pass that feeds them all;
- :mod:`.report`: JSON (schema in docs/inspect.md) and text;
- :mod:`.figures`: the PNG figures (matplotlib imported only here);
- :mod:`.compare`: two logs, frame by frame or signal by signal.
"""
