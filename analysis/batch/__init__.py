"""``vegetrack batch``: many drives replayed on a Dask cluster into one hive-partitioned Parquet dataset.

- :mod:`analysis.batch.cluster`: the client (an existing scheduler, or a LocalCluster sized to the machine)
- :mod:`analysis.batch.task`: one drive's task on a worker (replay, audit, commit)
- :mod:`analysis.batch.dataset`: the dataset layout, staging and renames
- :mod:`analysis.batch.manifest`: ``manifest.parquet``, one row per drive
- :mod:`analysis.batch.runner`: :func:`run_batch`, planning, skipping, submitting, recording
"""

from analysis.batch.cluster import local_size, open_client
from analysis.batch.dataset import check_dataset, dataset_lock
from analysis.batch.runner import BatchReport, expand_inputs, run_batch

__all__ = ["BatchReport", "check_dataset", "dataset_lock", "expand_inputs", "local_size", "open_client", "run_batch"]
