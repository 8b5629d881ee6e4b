"""Benchmarks, simulated participants and load: what drives a real server from outside (bots,
the latency and load benchmarks, throwaway PostgreSQL databases)."""
