"""Analysis of recorded runs: metric definitions and their evaluation over scenario windows.

``host.analysis.evaluate`` is the function :func:`host.analysis.evaluate.evaluate` (it shadows the
submodule of the same name; ``from host.analysis.evaluate import ...`` still reaches the module).
"""

from host.analysis.evaluate import evaluate
from host.analysis.metrics import METRIC_KEYS

__all__ = ["METRIC_KEYS", "evaluate"]
