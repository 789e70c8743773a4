"""LAGR learning by example (paper B): training, evaluation, scorecards, tables and plots."""
