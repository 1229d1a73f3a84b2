"""``kneectl`` command line.

Every command turns bad input into one line on stderr (``kneectl: error: ...``) and a non-zero
exit status, never a traceback (``KNEECTL_DEBUG=1`` shows it for developers).
"""

from __future__ import annotations

import os
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from kneectl import __version__
from kneectl.errors import KneectlError

app = typer.Typer(
    name="kneectl",
    help=(
        "Control system for actuated above-knee prostheses.\n\n"
        "recognize: run the Phase Recognition Module (patent FIG. 15) on a plantar-pressure "
        "recording (PhysioNet gaitpdb .txt, WFDB .hea, or kneectl CSV/Parquet) and write "
        "per-frame states, phases and portions of locomotion, heel strikes and toe-offs, a "
        "summary with cadence, and a timeline figure.\n\n"
        "validate: re-run the validation on ../shared/data and rewrite docs/validation.md."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


class Format(StrEnum):
    gaitpdb = "gaitpdb"
    wfdb = "wfdb"
    csv = "csv"
    parquet = "parquet"


class NanPolicy(StrEnum):
    error = "error"
    hold = "hold"


@app.command()
def recognize(
    input: Annotated[Path | None, typer.Argument(
        help="Recording to read. Omitted: the bundled 40 s gaitpdb sample (GaCo01_01).",
        show_default=False)] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.")] = Path(
        "out/recognize"),
    format: Annotated[Format | None, typer.Option(
        "--format", "-f", help="Input format; default: detected from the file.")] = None,
    layout: Annotated[str | None, typer.Option(
        help="Sensor layout from layouts.toml (gaitpdb, gaitndd, frames); default per format."
    )] = None,
    config: Annotated[Path | None, typer.Option(
        help="PRM configuration TOML (default: the packaged prm.toml).")] = None,
    nan: Annotated[NanPolicy, typer.Option(
        "--nan", help="Non-finite samples: 'error' stops, 'hold' repeats the previous value.")
    ] = NanPolicy.error,
    plot: Annotated[bool, typer.Option(help="Write timeline.png.")] = True,
) -> None:
    """Run the Phase Recognition Module on one recording.

    Writes DIR/frames.parquet (t, normalized pressures, sensor states, phase word, portion),
    DIR/events.csv (t,foot,event), DIR/summary.json (cadence in steps/min, strides, seconds per
    portion, unavailable events) and DIR/timeline.png.
    """
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from kneectl.analysis.pipeline import run_recognition, sample_path, summary, write_outputs

    path = input if input is not None else sample_path()
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  transient=True, disable=not sys.stderr.isatty()) as progress:
        task = progress.add_task(f"{path.name}: starting", total=None)

        def step(msg: str) -> None:
            progress.update(task, description=f"{path.name}: {msg}")

        run = run_recognition(path, format.value if format else None, layout, config,
                              nan_policy=nan.value, progress=step)
        step("writing outputs")
        written = write_outputs(run, out, plot=plot)
    s = summary(run)
    cad = s["cadence_steps_per_min"]
    typer.echo(f"{path}: {s['duration_s']:.1f} s, cadence "
               f"{'n/a' if cad is None else f'{cad:.1f}'} steps/min, "
               f"{s['strides']['left']['heel_strikes']} left / "
               f"{s['strides']['right']['heel_strikes']} right heel strikes, "
               f"calibration {s['calibration']['method']}")
    for p in written:
        typer.echo(f"  wrote {p}")


@app.command()
def validate(
    data: Annotated[Path, typer.Option(help="The shared data folder.")] = Path("../shared/data"),
    out: Annotated[Path, typer.Option(help="Markdown report to write.")] = Path(
        "docs/validation.md"),
) -> None:
    """Validate the PRM on every fitting record of the shared data; rewrite the report."""
    from kneectl.analysis.validation import write_validation_report

    text = write_validation_report(data, out)
    typer.echo(text.split("\n## ")[0])
    typer.echo(f"wrote {out}")


@app.command()
def version() -> None:
    """Print the kneectl version."""
    typer.echo(__version__)


def main() -> None:
    """Console entry point: one-line errors, non-zero exit, no traceback."""
    try:
        app(standalone_mode=False)
    except KneectlError as exc:
        typer.echo(f"kneectl: error: {exc}", err=True)
        sys.exit(2)
    except (typer.Exit, SystemExit) as exc:
        code = getattr(exc, "exit_code", getattr(exc, "code", 0))
        sys.exit(code if isinstance(code, int) else 1)
    except typer.Abort:
        typer.echo("kneectl: aborted", err=True)
        sys.exit(130)
    except Exception as exc:  # click usage errors and anything unexpected
        import click

        if isinstance(exc, click.ClickException):
            typer.echo(f"kneectl: error: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code)
        if os.environ.get("KNEECTL_DEBUG"):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else ""
        typer.echo(f"kneectl: internal error: {type(exc).__name__}: {msg} "
                   "(set KNEECTL_DEBUG=1 for the traceback)", err=True)
        sys.exit(1)


if __name__ == "__main__":  # pragma: no cover
    main()
