"""Every diagnostic as one command of a click group (``python -m diagnostics NAME ...``)."""

from __future__ import annotations

import click

from diagnostics import (
    direct_q_values,
    fall_blame,
    guide_probe,
    lagr_loops,
    lagr_protocol,
    time_budget,
)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main() -> None:
    """Diagnostics: instrumented reruns that print the figures the journal quotes."""


main.add_command(lagr_loops.main, "lagr-loops")
main.add_command(lagr_protocol.main, "lagr-protocol")
main.add_command(fall_blame.main, "fall-blame")
main.add_command(direct_q_values.main, "direct-q-values")
main.add_command(guide_probe.main, "guide-probe")
main.add_command(time_budget.main, "time-budget")
