"""Benchmarks: OMPL-style configs -> ompl.tools.Benchmark -> OMPL's log and SQLite database -> plots."""
from .config import BenchmarkConfig, PlannerEntry, load_config
from .plot import plot_database, table_markdown
from .runner import run_benchmark

__all__ = ["BenchmarkConfig", "PlannerEntry", "load_config", "run_benchmark", "plot_database", "table_markdown"]
