"""stt-rl: STL specs -> spatiotemporal tubes -> tube reward -> time-aware SAC, end to end in JAX."""

__version__ = "0.1.0"
