"""The stored formats otas-logs writes and reads back: the annotated log, the voxel map, provenance.

Each is written and read here only; the jobs and the sinks use these modules rather than the topics'
or records' layout.
"""
