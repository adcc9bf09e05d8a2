"""oins.io log tables: Parquet keeps every value, CSV export reads back bit for bit."""

import numpy as np
import pyarrow.parquet as pq
import pytest

from oins import io


def _awkward(rng, n=2000):
    """Values that break naive float printing: random doubles over many decades, specials."""
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    special = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1e22, 0.1, 1 / 3,
                        2.0**53, -(2.0**53) + 1])
    return np.concatenate([x, special])


def _same_bits(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def test_parquet_keeps_every_bit_and_ints_are_ints(tmp_path):
    rng = np.random.default_rng(11)
    x = _awkward(rng)
    k = rng.integers(-(2**40), 2**40, len(x)).astype(float)
    data = np.column_stack([x, k, np.where(np.arange(len(x)) % 7 == 0, np.nan, 3.0)])
    paths = io.write_table(tmp_path / "log", ["x_m", "k", "maybe"], data, fmt=["%.4f", "%d", "%d"])
    assert paths == [tmp_path / "log.parquet"]
    cols, back = io.read_table(tmp_path / "log")
    assert cols == ["x_m", "k", "maybe"]
    # NaN payloads aside, every double comes back as the same bits (not rounded to %.4f)
    assert _same_bits(np.nan_to_num(back[:, 0], nan=7.0), np.nan_to_num(x, nan=7.0))
    assert np.array_equal(back[:, 1], k)
    schema = pq.read_schema(tmp_path / "log.parquet")
    assert str(schema.field("k").type) == "int64"
    assert str(schema.field("maybe").type) == "double"  # a %d column with NaN stays float
    assert str(schema.field("x_m").type) == "double"


def test_csv_export_reads_back_bit_for_bit(tmp_path):
    rng = np.random.default_rng(12)
    data = np.column_stack([_awkward(rng), rng.integers(0, 40, 2012).astype(float), rng.uniform(0, 640, 2012)])
    io.write_table(tmp_path / "t", ["a", "prn", "u_px"], data, fmt=["%.4f", "%d", "%.4f"])
    io.export_csv(tmp_path / "t.parquet", tmp_path / "t.csv")
    cols_p, p = io.read_table(tmp_path / "t.parquet")
    cols_c, c = io.read_csv(tmp_path / "t.csv")
    assert cols_c == cols_p
    assert _same_bits(np.nan_to_num(c, nan=-1.0), np.nan_to_num(p, nan=-1.0))
    assert np.array_equal(np.isnan(c), np.isnan(p))
    first = (tmp_path / "t.csv").read_text().splitlines()[:2]
    assert first[0] == "a,prn,u_px" and "." not in first[1].split(",")[1]  # integers printed as integers


def test_csv_format_is_the_old_writer_and_bad_formats_refused(tmp_path):
    data = np.array([[0.5, 1.0], [1.25, 2.0]])
    io.write_table(tmp_path / "a", ["t_s", "n"], data, formats=("csv",), fmt=["%.2f", "%d"])
    io.write_csv(tmp_path / "b.csv", ["t_s", "n"], data, fmt=["%.2f", "%d"])
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert not (tmp_path / "a.parquet").exists()
    with pytest.raises(ValueError, match="formats"):
        io.write_table(tmp_path / "c", ["t_s"], data[:, :1], formats=("hdf5",))
    with pytest.raises(ValueError, match="columns"):
        io.write_table(tmp_path / "c", ["t_s"], data)


def test_same_table_same_bytes(tmp_path):
    data = np.random.default_rng(3).standard_normal((500, 4))
    for d in ("x", "y"):
        io.write_table(tmp_path / d, list("abcd"), data)
    assert (tmp_path / "x.parquet").read_bytes() == (tmp_path / "y.parquet").read_bytes()


def test_empty_table_and_unreadable_file(tmp_path):
    io.write_table(tmp_path / "e", ["t_s", "x"], np.zeros((0, 2)))
    cols, d = io.read_table(tmp_path / "e.parquet")
    assert cols == ["t_s", "x"] and d.shape == (0, 2)
    io.export_csv(tmp_path / "e.parquet", tmp_path / "e.csv")
    assert io.read_csv(tmp_path / "e.csv")[1].shape == (0, 2)
    (tmp_path / "bad.parquet").write_bytes(b"PAR1 not really")
    from oins.errors import DataFormatError

    with pytest.raises(DataFormatError, match="bad.parquet"):
        io.read_table(tmp_path / "bad.parquet")
    with pytest.raises(FileNotFoundError):
        io.read_table(tmp_path / "missing")


def test_decimals_round_only_the_named_columns(tmp_path):
    rng = np.random.default_rng(4)
    data = rng.uniform(0, 5, (3000, 2))
    io.write_table(tmp_path / "d", ["u_px", "err_px"], data, decimals={"err_px": 4})
    _, back = io.read_table(tmp_path / "d")
    assert np.array_equal(back[:, 0], data[:, 0])
    assert np.array_equal(back[:, 1], np.round(data[:, 1], 4)) and not np.array_equal(back[:, 1], data[:, 1])
    with pytest.raises(ValueError, match="unknown columns"):
        io.write_table(tmp_path / "d", ["u_px", "err_px"], data, decimals={"v_px": 4})


def test_parquet_is_written_a_row_group_at_a_time_with_exact_values(tmp_path, monkeypatch):
    """A table longer than PARQUET_ROWS_PER_GROUP: several row groups, every value back bit for
    bit, the integer columns still int64 (the decision is the whole column's, not a group's)."""
    import pyarrow.parquet as pq

    from oins import io

    monkeypatch.setattr(io, "PARQUET_ROWS_PER_GROUP", 1000)
    rng = np.random.default_rng(3)
    d = np.column_stack([rng.standard_normal(2500), rng.integers(-5, 5, 2500), rng.standard_normal(2500)])
    d[2400, 1] = 0.5  # one non-integer value in the last group: the whole column is float64
    d[:, 2] = np.round(d[:, 2], 2) + 1e-9
    io.write_table(tmp_path / "t", ["a", "b", "c"], d, formats=("parquet",), fmt=["%.17g", "%d", "%.4f"],
                   decimals={"c": 2})
    f = pq.ParquetFile(tmp_path / "t.parquet")
    assert f.metadata.num_row_groups == 3
    assert [str(t) for t in f.schema_arrow.types] == ["double", "double", "double"]
    cols, back = io.read_table(tmp_path / "t.parquet")
    assert np.array_equal(back[:, :2], d[:, :2]) and np.array_equal(back[:, 2], np.round(d[:, 2], 2))
    d[2400, 1] = 1.0
    io.write_table(tmp_path / "u", ["a", "b", "c"], d, formats=("parquet",), fmt=["%.17g", "%d", "%.4f"])
    assert str(pq.ParquetFile(tmp_path / "u.parquet").schema_arrow.types[1]) == "int64"


@pytest.mark.parametrize("fmt_name", ["parquet", "csv"])
def test_streamed_table_is_the_same_file_as_the_whole_one(tmp_path, monkeypatch, fmt_name):
    """TableWriter fed in random blocks (some empty) writes the bytes write_table writes for the
    whole table: row groups of exactly PARQUET_ROWS_PER_GROUP rows, the same CSV lines; nothing
    is in place before close()."""
    monkeypatch.setattr(io, "PARQUET_ROWS_PER_GROUP", 700)
    rng = np.random.default_rng(5)
    n = 2600
    d = np.column_stack([_awkward(rng, n - 12)[:n], rng.integers(-9, 9, n), rng.standard_normal(n)])
    fmt = ["%.17g", "%d", "%.6f"]
    io.write_table(tmp_path / "whole", ["a", "b", "c"], d, formats=(fmt_name,), fmt=fmt, decimals={"c": 3})
    suffix = "." + fmt_name
    w = io.TableWriter(tmp_path / "streamed", ["a", "b", "c"], formats=(fmt_name,), fmt=fmt, decimals={"c": 3},
                       int_columns=["b"])
    i = 0
    while i < n:
        k = int(rng.integers(0, 400))
        w.append(d[i:i + k])
        i += k
        assert not (tmp_path / ("streamed" + suffix)).exists()
    assert w.close() == [tmp_path / ("streamed" + suffix)]
    assert (tmp_path / ("whole" + suffix)).read_bytes() == (tmp_path / ("streamed" + suffix)).read_bytes()
    if fmt_name == "parquet":
        assert pq.ParquetFile(tmp_path / "streamed.parquet").metadata.num_row_groups == 4
        blocks = list(io.iter_table(tmp_path / "streamed.parquet", ["c", "a"]))
        assert [len(b) for _, b in blocks] == [700, 700, 700, 500] and blocks[0][0] == ["c", "a"]
        back = np.concatenate([b for _, b in blocks])
        assert _same_bits(back[:, 1], d[:, 0]) and np.array_equal(back[:, 0], np.round(d[:, 2], 3))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_streamed_table_refuses_a_non_integer_and_leaves_nothing_when_aborted(tmp_path):
    w = io.TableWriter(tmp_path / "t", ["a", "b"], formats=("parquet", "csv"), int_columns=["b"])
    w.append(np.array([[0.5, 1.0]]))
    with pytest.raises(ValueError, match="column b is int64"):
        w.append(np.array([[0.5, 1.5]]))
    w.abort()
    with pytest.raises(RuntimeError):
        with io.TableWriter(tmp_path / "u", ["a"]) as u:
            u.append(np.ones((3, 1)))
            raise RuntimeError("the run failed")
    assert list(tmp_path.iterdir()) == []
    with io.TableWriter(tmp_path / "empty", ["a", "b"], int_columns=["b"]):
        pass  # no rows: an empty table, as write_table of (0, 2) writes
    io.write_table(tmp_path / "empty2", ["a", "b"], np.zeros((0, 2)), fmt=["%g", "%d"])
    assert io.read_table(tmp_path / "empty.parquet")[1].shape == (0, 2)
    with pytest.raises(io_errors().DataFormatError, match="missing columns"):
        list(io.iter_table(tmp_path / "empty.parquet", ["a", "zz"]))


def io_errors():
    from oins import errors

    return errors


def test_read_table_reads_only_the_columns_asked_for(tmp_path):
    """``columns=``: the named columns the table has, in the table's order, the same values as a
    whole read, from Parquet and from CSV alike."""
    rng = np.random.default_rng(13)
    data = np.column_stack([_awkward(rng), rng.integers(0, 40, 2012).astype(float), rng.uniform(0, 640, 2012)])
    io.write_table(tmp_path / "t", ["a", "prn", "u_px"], data, fmt=["%.4f", "%d", "%.4f"])
    io.export_csv(tmp_path / "t.parquet", tmp_path / "t.csv")
    for path in (tmp_path / "t.parquet", tmp_path / "t.csv"):
        cols, whole = io.read_table(path)
        sub_cols, sub = io.read_table(path, columns=("u_px", "a", "not_there"))
        assert sub_cols == ["a", "u_px"]
        assert _same_bits(np.nan_to_num(sub, nan=-1.0), np.nan_to_num(whole[:, [0, 2]], nan=-1.0))
