"""Compare one field across dates: register the passes' plant maps, link plants, measure growth."""

from analysis.compare.core import CompareConfig, CompareResult, compare_passes, compare_runs, write_compare

__all__ = ["CompareConfig", "CompareResult", "compare_passes", "compare_runs", "write_compare"]
