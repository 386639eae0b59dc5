"""Table declarations: documentation in step, schemas consistent, reading edge cases."""

from pathlib import Path

import pyarrow as pa
import pytest

from fpkit.io import DatasetError, read_table
from fpkit.io.tables import TABLES, describe

DOCS = Path(__file__).resolve().parents[2] / "docs" / "tables.md"


def test_docs_tables_md_is_generated_from_the_declarations():
    assert describe() in DOCS.read_text(), "docs/tables.md is stale: regenerate it"


def test_every_column_documented_and_partition_keys_declared():
    for t in TABLES.values():
        names = [c.name for c in t.columns]
        assert len(names) == len(set(names))
        assert all(c.doc for c in t.columns)
        assert set(t.partition_by) <= set(names)
        # format 2 stores every column, partition keys included, in every file
        assert t.schema.names == names
        assert set(t.v1_file_schema.names) == set(names) - set(t.partition_by)


def test_read_table_errors_and_empty_tables(tmp_path):
    with pytest.raises(DatasetError, match="not an fpkit dataset"):
        read_table(tmp_path, "wifi")
    from fpkit.io import ingest
    from fpkit.io.uploads import write_tree
    from tests.conftest import pack
    write_tree(tmp_path / "t", [pack(0, n_steps=0)])
    ingest([tmp_path / "t"], tmp_path / "ds")
    with pytest.raises(DatasetError, match="unknown table 'wify'"):
        read_table(tmp_path / "ds", "wify")
    steps = read_table(tmp_path / "ds", "phone_steps")
    assert len(steps) == 0 and list(steps.columns) == [c.name for c in
                                                       TABLES["phone_steps"].columns]
    q = read_table(tmp_path / "ds", "quarantine")
    assert len(q) == 0
    import pyarrow.compute as pc
    w = read_table(tmp_path / "ds", "wifi", columns=["bssid", "rss_dbm"],
                   filter=pc.field("building_id") == "B1")
    assert list(w.columns) == ["bssid", "rss_dbm"] and len(w) == 12
    assert str(read_table(tmp_path / "ds", "submissions").floor.dtype) in ("int32", "Int32")
    assert TABLES["wifi"].full_schema.field("rss_dbm").type == pa.int16()
