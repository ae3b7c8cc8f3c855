"""The preset files (``*.toml``); the wheel ships them inside the package as ``otas_logs.pipelines``."""
