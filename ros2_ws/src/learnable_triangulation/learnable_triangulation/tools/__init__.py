"""The package's tools, apart from the node's own modules: ``lt-bag`` (``bag_tools``,
``bag_extract``), ``lt-demo`` (``demo``) and the benchmarks (``bench_memory``, ``bench_decode``).
They use the node (as a process, or its conversions) but the node never imports them."""
