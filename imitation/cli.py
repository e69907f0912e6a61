"""The ``dance`` command line: one command per pipeline stage, each a thin wrapper.

    raw.tsv / raw.c3d --ingest--> markers --angles--> joint angles @20 Hz
        --train--> run dir --analyze / video / run--> figures, mp4, reports

Every command turns an ``InputError`` into one line ``error: FILE[:LINE]: what is wrong``
on stderr and exit code 2.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mocap.files import InputError


class _Group(click.Group):
    """Click group that reports input errors as one line with exit code 2."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except InputError as exc:
            click.echo(f"error: {exc}", err=True)
            ctx.exit(2)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            ctx.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="dance")
def main() -> None:
    """dance: teach a simulated humanoid to imitate a motion-capture dance.

    \b
    Pipeline (each stage reads the previous stage's files):
      dance synth ymca            generate the synthetic YMCA capture (data/raw/ymca.tsv)
      dance ingest RAW            read QTM TSV / C3D, relabel, fill gaps -> data/processed/
      dance angles [NAME]         markers -> robot joint angles at 20 Hz
      dance train EXPERIMENT      learn to imitate with multiple paired models -> runs/
    """


def _echo_summary(lines: list[str]) -> None:
    for line in lines:
        click.echo(line)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
