"""Reading campaign uploads and writing/reading fpkit datasets.

Main entry points: :func:`ingest` (campaign uploads into a dataset), :func:`read_table` (a table
as a DataFrame), :func:`open_table` (a ``pyarrow.dataset.Dataset``), :func:`read_site`. Table
columns, units and dtypes: :mod:`fpkit.io.tables` (``print(fpkit.io.tables.describe())``).
"""

from fpkit.io.dataset import DatasetBusy, DatasetError, open_table, read_table, transaction
from fpkit.io.ingestion import IngestError, IngestReport, ingest
from fpkit.io.site import SiteError, read_site
from fpkit.io.sources import Limits
from fpkit.io.tables import TABLES, describe

__all__ = ["ingest", "IngestReport", "IngestError", "read_table", "open_table", "read_site",
           "SiteError", "DatasetError", "DatasetBusy", "transaction", "Limits", "TABLES",
           "describe"]
