"""stt-rl benchmarks: throughput and time-to-result scripts. Each module has ``main(argv) -> dict``
and writes a JSON under benchmarks/results/; ``python -m benchmarks`` runs them all (run_all.py)."""
