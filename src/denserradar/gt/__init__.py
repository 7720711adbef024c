"""Dense 3D occupancy ground truth from stitched LiDAR (paper Sec. III-B).

Light imports only here: :func:`load_gt` / :func:`densify` for the training code; the pipeline lives in
:mod:`denserradar.gt.pipeline` (``GTPipeline``) and whole runs in :mod:`denserradar.gt.runner` (``run_gt``).
"""

from denserradar.gt.store import densify, load_gt

__all__ = ["densify", "load_gt"]
