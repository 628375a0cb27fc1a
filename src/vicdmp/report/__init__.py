"""Evaluation and reporting: metrics, statistics, figures, tables, recordings."""
