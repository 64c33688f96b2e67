"""Runs and their results: the SIL runner, run folders, metrics, timing, plots and reports."""
