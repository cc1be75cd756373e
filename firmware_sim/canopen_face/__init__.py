"""The drive's CANopen face: CiA 301 services and CiA 402 objects over the protocol-agnostic drive core.

Modules, one job each:

- :mod:`.objects`: the object dictionary from ``dbc/pmsm_drive.eds`` (loaded by ``canopen.import_od``)
  and :class:`~.objects.ObjectStore`, the live values with CiA 301 access checks and abort codes;
- :mod:`.sdo`: the SDO server (expedited, segmented; every bad request answered with an abort);
- :mod:`.pdo`: 4 RPDOs and 4 TPDOs, remappable by SDO, synchronous and event-driven;
- :mod:`.nmt`: NMT slave states and commands, heartbeat consumer;
- :mod:`.emcy`: EMCY producer, error register 0x1001, error history 0x1003;
- :mod:`.profile`: profile-velocity ramp and statusword bits (pure functions);
- :mod:`.drive_objects`: units and the CiA 402 objects that are core parameters;
- :mod:`.face`: :class:`~.face.CanopenFace`, the adapter the pacing loop runs;
- :mod:`.bench_port`: the emulated bench's frames (``dbc/bench.dbc``) next to the face;
- :mod:`.eds_table`: the object table of docs/canopen.md, generated from the EDS.

What comes from the ``canopen`` package: the EDS parser and object dictionary (types, access,
defaults, limits, encoding), the NMT state names. Hand-written: the slave-side SDO server, PDO
engine, NMT/heartbeat and EMCY logic, because the package's slave classes send from its own threads
on the wall clock and this face must run at slice boundaries on drive time (deterministic lockstep).
"""
