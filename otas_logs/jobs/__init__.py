"""Jobs: whole runs that connect sources, stages and sinks (one image, one log, many logs)."""
