"""The ``denserradar`` command line: one typer app.

Each part keeps its commands in its own ``commands.py`` (imports of heavy libraries happen inside the
command functions, so ``denserradar --help`` stays fast); this module only wires them together and
turns our exceptions into one clear line instead of a traceback.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from denserradar.errors import DenserRadarError

app = typer.Typer(
    name="denserradar",
    help="DenserRadar: dense 4D radar point clouds. Simulate, build dense GT, run CFAR, train, detect, evaluate.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
config_app = typer.Typer(help="Inspect the typed configuration.", no_args_is_help=True)
app.add_typer(config_app, name="config")


@config_app.command("show")
def config_show(config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML file of partial overrides.")):
    """Print the resolved configuration (defaults + overrides) as YAML, with its hash.

    Example: denserradar config show --config configs/paper.yaml
    """
    from denserradar.config import config_hash, load_project_config, to_yaml

    cfg = load_project_config(config)
    typer.echo(f"# config hash: {config_hash(cfg)}")
    typer.echo(to_yaml(cfg), nl=False)


@app.command("version")
def version():
    """Print the package version."""
    from denserradar import __version__

    typer.echo(__version__)


def _register_commands() -> None:
    """Attach each part's commands (one line per part)."""
    # -- registered commands (each part adds its own line) --
    from denserradar.synth.commands import synth; app.command("synth")(synth)  # noqa: E702
    from denserradar.cfar.commands import cfar; app.command("cfar")(cfar)  # noqa: E702
    from denserradar.pipeline.commands import demo, experiment; app.command("demo")(demo); app.command("experiment")(experiment)  # noqa: E702
    from denserradar.gt.commands import gt; app.command("gt")(gt)  # noqa: E702
    from denserradar.train.commands import detect, train; app.command("train")(train); app.command("detect")(detect)  # noqa: E702
    from denserradar.metrics.commands import evaluate; app.command("evaluate")(evaluate)  # noqa: E702
    from denserradar.io.commands import info; app.command("info")(info)  # noqa: E702
    from denserradar.odometry.commands import odometry; app.command("odometry")(odometry)  # noqa: E702


_register_commands()


def main(argv: list[str] | None = None) -> None:
    """Entry point of the console script; our errors become one line on stderr and exit code 2."""
    try:
        app(args=argv, standalone_mode=False)
    except DenserRadarError as exc:
        typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        typer.secho("aborted", err=True)
        sys.exit(130)
    except Exception as exc:
        # Usage errors (bad option, missing argument): typer may bundle its own click, so match by shape.
        if hasattr(exc, "show") and hasattr(exc, "exit_code"):
            exc.show()
            sys.exit(exc.exit_code)
        raise
