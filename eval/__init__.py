"""Viewer-free evaluation, metrics, comparisons with recorded runs, reports and benchmarks."""
