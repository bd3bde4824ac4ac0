"""The `dexprefs` command: the one place that ties server, worker and sim together."""
