"""The paper-reproduction report behind ``pmsm-host repro``.

Small modules, one job each:

- :mod:`host.report.runner` runs (scenario, controller, drive overrides) in parallel worker
  processes and returns metrics and a decimated series for the figures;
- :mod:`host.report.bounds` computes the physical limits (current-limited start-up, loop delay,
  cogging ripple, linear PI estimates) from the actual ``DriveCfg`` and ``MotorPars``;
- :mod:`host.report.claims` lists what the paper claims (Tables 4, 5, 6 and a few text claims);
- :mod:`host.report.verdicts` compares the paper's numbers with ours and with the bounds;
- :mod:`host.report.figures` draws the counterparts of the paper's Figs. 5-9;
- :mod:`host.report.markdown` writes ``report.md``; :mod:`host.report.build` ties them together.
"""

from __future__ import annotations

from host.report.build import DEFAULT_CONTROLLERS, ReproResult, build_report

__all__ = ["DEFAULT_CONTROLLERS", "ReproResult", "build_report"]
