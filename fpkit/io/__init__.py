"""Reading campaign uploads and writing/reading fpkit datasets.

Main entry points: :func:`ingest` (campaign uploads into a dataset), :func:`read_table` (a table
as a DataFrame), :func:`open_table` (a ``pyarrow.dataset.Dataset``), :func:`read_site`. Table
columns, units and dtypes: :mod:`fpkit.io.tables` (``print(fpkit.io.tables.describe())``).

The names are imported on first use, so that a module reading datasets (the localizers, a
Dask worker's unit) does not load the upload decoder and its compiler with them.
"""

from fpkit._lazy import lazy_names

#: public name -> module
_LAZY = {
    "DatasetBusy": "fpkit.io.dataset", "DatasetError": "fpkit.io.dataset",
    "open_table": "fpkit.io.dataset", "read_table": "fpkit.io.dataset",
    "transaction": "fpkit.io.dataset",
    "IngestError": "fpkit.io.ingestion", "IngestReport": "fpkit.io.ingestion",
    "ingest": "fpkit.io.ingestion",
    "SiteError": "fpkit.io.site", "read_site": "fpkit.io.site",
    "Limits": "fpkit.io.sources",
    "TABLES": "fpkit.io.tables", "describe": "fpkit.io.tables",
}

__all__ = ["ingest", "IngestReport", "IngestError", "read_table", "open_table", "read_site",
           "SiteError", "DatasetError", "DatasetBusy", "transaction", "Limits", "TABLES",
           "describe"]


__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY, public=__all__)
