"""Benchmarks and figures that wire the packages together (no logic worth testing on its own)."""
