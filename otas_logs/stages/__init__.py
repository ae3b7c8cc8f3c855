"""The OTAS stages as pure tensor functions over batches: reduce, cluster, pool, prompt, refine."""
