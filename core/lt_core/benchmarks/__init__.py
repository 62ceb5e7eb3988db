"""Small throughput benchmarks of lt_core components (run a module with ``python -m``)."""
