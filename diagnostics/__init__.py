"""Diagnostics: instrumented reruns of the experiments that answer a question the reports do
not, each printing the figures the journal quotes. Not part of the installed packages, of
``make figures`` or of ``make bench``; run from the repository root::

    .venv/bin/python -m diagnostics --help
    .venv/bin/python -m diagnostics lagr-loops --scale paper

They may reach into the experiments (rerun a unit with a logging policy), so an experiment's
change can break one: ``tests/diagnostics`` starts each at a small size.
"""
