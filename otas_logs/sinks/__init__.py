"""Outputs: the annotated log's writer thread, Rerun recordings, dataset label files and layouts."""
