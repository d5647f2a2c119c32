"""Command-line interface (I/O layer: depends on the core, never the reverse)."""
