"""Helpers shared by the benchmarks (and the tests that check the same properties at small scale)."""
