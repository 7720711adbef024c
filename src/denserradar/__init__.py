"""denserradar: dense 4D mmWave radar point clouds (DenserRadar) and the tools around it."""

__version__ = "0.1.0"
