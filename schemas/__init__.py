"""The message definitions otas-logs writes; the wheel ships them inside the package as ``otas_logs.schemas``."""
