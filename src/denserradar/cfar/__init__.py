"""CFAR baselines: CA / OS / GO / SO detectors (pure N-d array functions), the K-Radar devkit's cube
CFAR reproduced exactly, polar CFAR on the 4D tensor, point-budget solving, and the ``cfar`` command.

Modules: :mod:`.detectors` (thresholds), :mod:`.kradar` (devkit cube CFAR, cube builder),
:mod:`.polar` (tensor CFAR), :mod:`.sweep` (budgets), :mod:`.pipeline` (``run_cfar``, ``CFARPipeline``),
:mod:`.commands` (CLI). Heavy parts are imported on use.
"""

from denserradar.cfar.detectors import ca_cfar, cfar_score, go_cfar, os_cfar, so_cfar

__all__ = ["ca_cfar", "cfar_score", "go_cfar", "os_cfar", "so_cfar"]
