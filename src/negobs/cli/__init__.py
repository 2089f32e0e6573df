"""The ``negobs`` command line: one command per pipeline stage, thin over the library.

Each command group has a module here (``negobs.cli.<group>``) with ``register(app,
synth_app)`` that adds its commands. Library modules are imported inside the commands, so ``negobs
--help`` and the
deployed commands (``detect``, ``localize``) never import torch.
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path

# Keep every dependency quiet and offline (see README, "Offline").
for _var, _value in {
    "NO_ALBUMENTATIONS_UPDATE": "1",
    "DVC_NO_ANALYTICS": "1",
    "ITERATIVE_DO_NOT_TRACK": "1",
    "YOLO_OFFLINE": "True",
    "YOLO_AUTOINSTALL": "0",
    # OpenMP threads sleep instead of spinning while waiting: much faster training on a
    # machine whose cores are shared with other work
    "OMP_WAIT_POLICY": "PASSIVE",
    # numpy's products in the geometry / ride loop are tall and thin (N points x 3):
    # OpenBLAS threads cost more than they gain there (measured: the ride loop's geometry
    # 2.5x slower on a shared 2-core machine, benchmarks/bench_ride.py); set it to override
    "OPENBLAS_NUM_THREADS": "1",
}.items():
    os.environ.setdefault(_var, _value)

import typer  # noqa: E402

from negobs import __version__  # noqa: E402
from negobs.core.errors import (  # noqa: E402
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    NegobsError,
    missing_extra,
)

app = typer.Typer(
    name="negobs",
    help="Negative obstacles for wheelchairs: data, detectors, runtime, localisation, geometry.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
synth_app = typer.Typer(help="Generate synthetic data with exact ground truth.",
                        no_args_is_help=True)
app.add_typer(synth_app, name="synth")

STAGE_CLIS = (
    "negobs.cli.data",
    "negobs.cli.labels",
    "negobs.cli.train",
    "negobs.cli.evaluate",
    "negobs.cli.export",
    "negobs.cli.runtime",
    "negobs.cli.localize",
    "negobs.cli.geometry",
    "negobs.cli.ride",
    "negobs.cli.synth",
    "negobs.cli.release",
)

for _module in STAGE_CLIS:
    importlib.import_module(_module).register(app, synth_app)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"negobs {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """negobs: run `negobs COMMAND --help` for each stage."""


@app.command("summary")
def summary_cmd(
    headline: Path = typer.Option(None, "--headline", help="also write the headline numbers "
                                  "(AP50, FPS, the rides' late and unsafe counts) to this "
                                  "JSON (dvc metrics; docs/outputs.md)"),
    markdown: Path = typer.Option(None, "--markdown", help="also write the results block "
                                  "(every number of the run, with its commit, date and "
                                  "machine) to this Markdown file"),
    readme: Path = typer.Option(None, "--readme", help="put the block of --block into this "
                                "README between its two 'negobs summary --readme' lines"),
    block: Path = typer.Option(Path("eval/demo-results.md"), "--block",
                               help="the run's results block (the summary stage writes it)"),
) -> None:
    """Show where the pipeline's results are and print the headline tables."""
    from negobs.lab.summary import (
        summarize,
        write_headline,
        write_readme_block,
        write_results_markdown,
    )

    if readme is not None:
        write_readme_block(readme, block)
        typer.echo(f"-> {readme} (results block from {block})")
        return
    summarize()
    if headline is not None:
        write_headline(headline)
        typer.echo(f"-> {headline}")
    if markdown is not None:
        write_results_markdown(markdown)
        typer.echo(f"-> {markdown}")


def fail(err: NegobsError) -> int:
    """Print one clear line for an expected failure; return its exit code."""
    typer.secho(f"error: {err}", fg=typer.colors.RED, err=True)
    return err.exit_code


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script: maps errors to documented exit codes.

    Click's own usage errors print their usage line and exit 2; a ``NegobsError`` prints one
    line naming the file and exits with its code; an import of an optional dependency that is
    not installed names the extra to install (exit 6); anything else is a bug (exit 70).
    """
    try:
        app(args=argv, prog_name="negobs", standalone_mode=True)
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except NegobsError as err:
        return fail(err)
    except ImportError as exc:
        err = missing_extra(exc)
        if err is None:
            return _internal(exc)
        return fail(err)
    except KeyboardInterrupt:
        typer.secho("interrupted: no partial output was kept", err=True)
        return EXIT_INTERRUPTED
    except Exception as exc:
        return _internal(exc)
    return 0


def _internal(exc: Exception) -> int:
    """A bug: one line (or the traceback with NEGOBS_DEBUG=1); exit 70."""
    if os.environ.get("NEGOBS_DEBUG"):
        raise exc
    typer.secho(
        f"internal error: {type(exc).__name__}: {exc} (set NEGOBS_DEBUG=1 for the traceback)",
        fg=typer.colors.RED,
        err=True,
    )
    return EXIT_INTERNAL


def run() -> None:  # pragma: no cover - console script shim
    sys.exit(main())

