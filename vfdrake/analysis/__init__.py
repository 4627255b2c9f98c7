"""Metrics, plots and frequency analysis of the task diagrams."""
