"""Train / validation splits of frame keys (the record stored in checkpoints and results).

* ``blocks`` (default, honest): contiguous blocks per sequence with a gap;
* ``sequence``: whole sequences;
* ``paper``: random 80/20 over frames of the first 5 sequences — neighbouring frames leak across the
  split, as in the paper.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from denserradar.errors import ConfigError
from denserradar.io.kradar import natural_key
from denserradar.io.types import FrameKey


def split_frames(keys: Iterable[FrameKey], *, method: str = "blocks", val_fraction: float = 0.2,
                 block_frames: int = 20, gap_frames: int = 2, paper_sequences: int = 5, seed: int = 0
                 ) -> dict:
    """Split frame keys into train and val.

    * ``blocks``: per sequence, frames (sorted by index) form contiguous blocks of ``block_frames``;
      ``round(val_fraction · blocks)`` (>= 1) seeded-random blocks of all sequences go to val and
      ``gap_frames`` train frames on each side of every val block are dropped (no near-duplicate
      neighbours across the split).
    * ``sequence``: ``round(val_fraction · sequences)`` (>= 1) seeded-random sequences go to val.
    * ``paper``: frames of the first ``paper_sequences`` sequences, a seeded random 80/20 over frames.

    Returns ``{"method", "train": [str], "val": [str], "dropped": [str], "params": {...}}`` (keys as
    ``"seq/RRRRR"``), the record stored in checkpoints and results.
    """
    keys = sorted(set(keys), key=lambda k: (natural_key(k.sequence), k.radar_index))
    if not keys:
        raise ConfigError("no frames to split")
    rng = np.random.default_rng(seed)
    by_seq: dict[str, list[FrameKey]] = {}
    for k in keys:
        by_seq.setdefault(k.sequence, []).append(k)
    seqs = list(by_seq)
    train: list[FrameKey] = []
    val: list[FrameKey] = []
    dropped: list[FrameKey] = []
    if method == "paper":
        chosen = [k for s in seqs[:paper_sequences] for k in by_seq[s]]
        perm = rng.permutation(len(chosen))
        n_train = int(round((1 - val_fraction) * len(chosen)))
        train = [chosen[i] for i in sorted(perm[:n_train])]
        val = [chosen[i] for i in sorted(perm[n_train:])]
    elif method == "sequence":
        if len(seqs) < 2:
            raise ConfigError(f"split 'sequence' needs >= 2 sequences, found {len(seqs)}; use 'blocks'")
        n_val = min(len(seqs) - 1, max(1, int(round(val_fraction * len(seqs)))))
        val_seqs = set(rng.choice(seqs, size=n_val, replace=False).tolist())
        for s in seqs:
            (val if s in val_seqs else train).extend(by_seq[s])
    elif method == "blocks":
        if block_frames < 1 or gap_frames < 0:
            raise ValueError("block_frames must be >= 1 and gap_frames >= 0")
        # blocks of all sequences are pooled, so the val share is close to val_fraction even when each
        # sequence holds only a few blocks
        blocks = [(s, by_seq[s][i:i + block_frames]) for s in seqs for i in range(0, len(by_seq[s]), block_frames)]
        if len(blocks) < 2:
            raise ConfigError(f"split 'blocks' needs >= 2 blocks of {block_frames} frames, found {len(blocks)}")
        n_val = min(len(blocks) - 1, max(1, int(round(val_fraction * len(blocks)))))
        val_blocks = set(rng.choice(len(blocks), size=n_val, replace=False).tolist())
        for s in seqs:
            frames = by_seq[s]
            flags = np.concatenate([np.full(len(b), j in val_blocks) for j, (bs, b) in enumerate(blocks) if bs == s])
            # train frames within gap_frames positions of a val frame are dropped
            near = np.zeros(len(frames), dtype=bool)
            for j in np.flatnonzero(flags):
                near[max(0, j - gap_frames):j + gap_frames + 1] = True
            for k, is_val, is_near in zip(frames, flags, near):
                (val if is_val else dropped if is_near else train).append(k)
    else:
        raise ConfigError(f"unknown split {method!r}; choose blocks, sequence or paper")
    if not train or not val:
        raise ConfigError(f"split {method!r} left {len(train)} train and {len(val)} val frames; "
                          "need more frames or a smaller block_frames")
    return {"method": method, "train": [str(k) for k in train], "val": [str(k) for k in val],
            "dropped": [str(k) for k in dropped],
            "params": {"val_fraction": val_fraction, "block_frames": block_frames, "gap_frames": gap_frames,
                       "paper_sequences": paper_sequences, "seed": seed}}
