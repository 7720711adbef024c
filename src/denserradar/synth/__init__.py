"""The simulated K-Radar world: street scenes, an OS2-64-like LiDAR and a 4D radar with real physics.

Public API::

    synthesize_dataset(out, *, sequences, frames, preset, seed, weather, workers)   # files on disk
    SequenceSimulator(SynthConfig(...), sequence_index=0).simulate_frame(i)       # one frame in memory
"""

from denserradar.synth.config import WEATHER_CONDITIONS, SynthConfig
from denserradar.synth.sequence import SequenceSimulator, SimFrame, synthesize_dataset

__all__ = ["WEATHER_CONDITIONS", "SequenceSimulator", "SimFrame", "SynthConfig", "synthesize_dataset"]
