"""Benchmarks of sb3-scic: learning curves, training throughput, estimator and wrapper speed."""
