"""Evaluation: datasets with ground truth, metrics, reports."""
