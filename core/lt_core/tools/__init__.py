"""Command-line tools of lt_core (demo, benchmarks)."""
