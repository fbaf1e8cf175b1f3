"""The golden tables' comparison: numbers to 1e-9 relative, text exactly, rows in order."""
from __future__ import annotations

from tables import table_differences


def write(path, text):
    path.write_text(text)
    return path


def test_last_bits_differ_but_the_table_is_the_same(tmp_path):
    golden = write(tmp_path / "g.csv", "label,x,f\nE,11766.89351831066,24.667272070313462\n,0.0,1.0\n")
    other_cpu = write(tmp_path / "a.csv", "label,x,f\nE,11766.893518310661,24.667272070313473\n,1e-17,1.0\n")
    assert table_differences(other_cpu, golden) == []


def test_a_number_beyond_the_tolerance_a_changed_pick_or_row_is_a_difference(tmp_path):
    golden = write(tmp_path / "g.csv", "label,x,f\nE,1.0,2.0\n,3.0,4.0\n")
    assert table_differences(write(tmp_path / "a.csv", "label,x,f\nE,1.0,2.00000001\n,3.0,4.0\n"), golden) == [
        "row 1, f: '2.00000001' instead of '2.0'"]
    assert table_differences(write(tmp_path / "b.csv", "label,x,f\n,1.0,2.0\nE,3.0,4.0\n"), golden) == [
        "row 1, label: '' instead of 'E'", "row 2, label: 'E' instead of ''"]
    assert table_differences(write(tmp_path / "c.csv", "label,x,f\nE,1.0,2.0\n"), golden) == ["1 rows instead of 2"]
    assert table_differences(write(tmp_path / "d.csv", "label,f,x\nE,2.0,1.0\n,4.0,3.0\n"), golden)


def test_dropped_columns_are_not_compared(tmp_path):
    golden = write(tmp_path / "g.csv", "generation,seconds\n1,2.4\n")
    assert table_differences(write(tmp_path / "a.csv", "generation,seconds\n1,9.9\n"), golden, drop=("seconds",)) == []
