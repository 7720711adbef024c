"""What every command of the ``denserradar`` CLI shares: output, the global options, checks on paths.

The ``*/commands.py`` modules import this (never :mod:`denserradar.cli`, which imports them):

* :func:`console` — a rich Console honouring ``--quiet`` (and silent on torchrun ranks > 0); when the
  output is not a terminal (piped to a file) it is wide, so tables are not cut to 80 columns.
* :func:`show_progress` — whether progress bars are wanted (not with ``--quiet``, not on rank > 0).
* :func:`output_dir` — an OUT folder argument, refused in one line *before* anything is written when it
  is an existing file (or lies inside one).
* :func:`existing` — an input path that must exist (a file or a folder), checked before any work.
* :func:`name_value_pairs` — the items of a repeatable ``NAME=VALUE`` option (``--pred A=runs/a``) as a
  dict in the order given; a malformed or repeated item is one line naming the option and the item.

Config keys are overridden by flags with :func:`denserradar.config.flag_overrides` (one way for all).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from denserradar.errors import ConfigError, MissingDataError

PIPE_WIDTH = 200  # columns of the console when the output is a file or a pipe

_state = {"quiet": False}


def is_secondary_rank() -> bool:
    """True in a torchrun worker other than rank 0 (only rank 0 prints)."""
    return os.environ.get("RANK", "0") not in ("", "0")


def set_global_options(*, quiet: bool = False, log_level: str | None = None) -> None:
    """Apply the global options (called by the app's callback before every command)."""
    _state["quiet"] = bool(quiet) or is_secondary_rank()
    level = log_level.upper() if log_level else ("WARNING" if _state["quiet"] else "INFO")
    logging.basicConfig(format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("denserradar").setLevel(level)


def quiet() -> bool:
    return _state["quiet"] or is_secondary_rank()


def show_progress(no_progress: bool = False) -> bool:
    """Progress bars on, unless ``--quiet`` (global), a command's own ``no_progress``, or rank > 0."""
    return not (no_progress or quiet())


def console(*, stderr: bool = False, record: bool = False):
    """A rich Console for a command's tables and messages (see the module docstring)."""
    from rich.console import Console

    probe = Console(stderr=stderr)
    width = None if probe.is_terminal else max(probe.width, PIPE_WIDTH)
    if record and quiet():
        import io

        # a recording console keeps what it prints (console.txt) even when --quiet silences the screen
        return Console(file=io.StringIO(), record=True, width=width or probe.width)
    return Console(stderr=stderr, record=record, width=width, quiet=quiet())


def echo(message: str) -> None:
    """One informational line on stdout (silent with ``--quiet`` and on rank > 0)."""
    if not quiet():
        import typer

        typer.echo(message)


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
