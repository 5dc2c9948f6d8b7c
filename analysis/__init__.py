"""Evaluation, benchmarks, reports and comparisons."""
