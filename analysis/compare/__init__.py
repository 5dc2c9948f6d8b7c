"""Compare one field across dates: register the passes' plant maps, link plants, measure growth."""

from analysis.compare.core import CompareConfig, CompareResult, compare_passes, compare_runs, write_compare
from analysis.compare.passes import field_list, load_dataset_passes, parse_date

__all__ = [
    "CompareConfig",
    "CompareResult",
    "compare_passes",
    "compare_runs",
    "field_list",
    "load_dataset_passes",
    "parse_date",
    "write_compare",
]
