"""What every command of the ``denserradar`` CLI shares: output, the global options, checks on paths.

The ``*/commands.py`` modules import this (never :mod:`denserradar.cli`, which imports them):

* :func:`console`, :func:`show_progress`, :func:`echo`, :func:`set_global_options` — the one console and
  the global ``--quiet`` / ``--log-level``, defined in :mod:`denserradar.console` (the bottom layer, so the
  training loop and the protocol runner print through the same console) and handed on from here.
* :func:`output_dir` — an OUT folder argument, refused in one line *before* anything is written when it
  is an existing file (or lies inside one).
* :func:`existing` — an input path that must exist (a file or a folder), checked before any work.
* :func:`name_value_pairs` — the items of a repeatable ``NAME=VALUE`` option (``--pred A=runs/a``) as a
  dict in the order given; a malformed or repeated item is one line naming the option and the item.

Config keys are overridden by flags with :func:`denserradar.config.flag_overrides` (one way for all).
"""

from __future__ import annotations

from pathlib import Path

from denserradar.console import (
    PIPE_WIDTH,
    console,
    echo,
    is_secondary_rank,
    quiet,
    set_global_options,
    show_progress,
)
from denserradar.errors import ConfigError, MissingDataError

__all__ = ["PIPE_WIDTH", "console", "echo", "existing", "is_secondary_rank", "name_value_pairs", "output_dir",
           "quiet", "set_global_options", "show_progress"]


def output_dir(path: Path, what: str = "OUT") -> Path:
    """``path`` as an output folder: it may exist as a folder or not exist yet; an existing file (or a file
    where a parent folder should be) is refused with one line, before anything is written."""
    path = Path(path)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                where = "" if p == path else f" (its parent {p} is a file)"
                raise ConfigError(f"{what} {path}: is an existing file{where}, not a folder; "
                                  "choose another output folder")
            break
    return path


def existing(path: Path, what: str, *, folder: bool | None = None) -> Path:
    """``path`` must exist (``folder``: True = a folder, False = a file, None = either)."""
    path = Path(path)
    if not path.exists():
        raise MissingDataError(path, f"{what} not found")
    if folder is True and not path.is_dir():
        raise MissingDataError(path, f"{what} must be a folder, got a file")
    if folder is False and not path.is_file():
        raise MissingDataError(path, f"{what} must be a file, got a folder")
    return path


def name_value_pairs(items: list[str], option: str, *, form: str = "NAME=VALUE") -> dict[str, str]:
    """The items of a repeatable ``NAME=VALUE`` option as ``{name: value}``, in the order given.

    ``form`` is how the option's help spells an item (``METHOD=DIR``); its left part names the name in the
    duplicate message. An item without ``=``, with an empty name or an empty value, or a name given twice
    is refused with one line (a ``typer.BadParameter``) naming ``option`` and the item. The value is all
    after the first ``=`` (it may contain ``=``).
    """
    import typer

    pairs: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise typer.BadParameter(f"{option} must be {form}, got {item!r}")
        if name in pairs:
            noun = form.partition("=")[0].lower() or "name"
            raise typer.BadParameter(f"{option}: {noun} {name!r} given twice ({item!r})")
        pairs[name] = value
    return pairs
