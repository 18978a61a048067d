"""Benchmarks. Each module has ``main(args)`` (args: json, repeats, quick) and uses :mod:`core.bench.common`."""
