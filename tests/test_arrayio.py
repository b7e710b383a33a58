"""gen.arrayio: .npy/.csv sample files, round trips and every error path."""

import numpy as np
import pytest

from robocordic.gen.arrayio import (ArrayFileError, check_representable, first_unrepresentable, load_array,
                                   representable_rows, save_array)
from robocordic.hdl.fixed import FixedFormat


@pytest.mark.parametrize("suffix", [".npy", ".csv", ".CSV"])
@pytest.mark.parametrize("tail", [(3,), (4, 4), (3, 6)])
def test_round_trip_exact(tmp_path, suffix, tail):
    rng = np.random.default_rng(1)
    arr = rng.normal(size=(7, *tail)) * 10.0 ** rng.integers(-8, 8, size=(7, *tail))
    path = save_array(tmp_path / "d" / f"a{suffix}", arr)
    back = load_array(path, shape_tail=tail)
    assert back.shape == arr.shape and back.dtype == np.float64
    assert np.array_equal(back, arr)  # %.17g round-trips float64 exactly


def test_csv_layout_is_row_major_with_header(tmp_path):
    pose = np.arange(16.0).reshape(1, 4, 4)
    path = save_array(tmp_path / "p.csv", pose, columns=[f"T{i}{j}" for i in range(4) for j in range(4)])
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# T00,T01")
    assert [float(v) for v in lines[1].split(",")] == list(range(16))
    assert load_array(path, shape_tail=(4, 4))[0, 1, 0] == 4.0


def test_csv_wildcard_tail_and_comments(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("# q0..q5, qd0..qd5, qdd0..qdd5\n\n" + ",".join(map(str, range(18))) + "\n")
    arr = load_array(path, shape_tail=(3, None))
    assert arr.shape == (1, 3, 6) and arr[0, 2, 0] == 12.0


def test_npy_int_and_bool_become_float(tmp_path):
    np.save(tmp_path / "i.npy", np.array([[1, 2, 3]], dtype=np.int32))
    assert load_array(tmp_path / "i.npy", shape_tail=(3,)).dtype == np.float64


def test_missing_file(tmp_path):
    with pytest.raises(ArrayFileError, match=r"input file .*nope\.npy does not exist"):
        load_array(tmp_path / "nope.npy", shape_tail=(3,))


def test_directory(tmp_path):
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(ArrayFileError, match="is a directory"):
        load_array(tmp_path / "d.csv")
    with pytest.raises(ArrayFileError, match="is a directory"):
        save_array(tmp_path / "d.csv", np.zeros((1, 3)))


@pytest.mark.parametrize("fn", ["x.txt", "x", "x.npz"])
def test_wrong_extension(tmp_path, fn):
    (tmp_path / fn).write_text("1,2,3\n")
    with pytest.raises(ArrayFileError, match=r"unsupported extension.*\.npy, \.csv"):
        load_array(tmp_path / fn, shape_tail=(3,))
    with pytest.raises(ArrayFileError, match="unsupported extension"):
        save_array(tmp_path / ("o" + fn), np.zeros((1, 3)), name="output")


def test_npy_wrong_shape_says_expected_and_got(tmp_path):
    np.save(tmp_path / "a.npy", np.zeros((5, 4)))
    with pytest.raises(ArrayFileError, match=r"expected shape \(N, 3\), got \(5, 4\)"):
        load_array(tmp_path / "a.npy", shape_tail=(3,))
    np.save(tmp_path / "p.npy", np.zeros((4, 4)))
    with pytest.raises(ArrayFileError, match=r"expected shape \(N, 4, 4\), got \(4, 4\).*leading axis"):
        load_array(tmp_path / "p.npy", name="poses", shape_tail=(4, 4))
    np.save(tmp_path / "e.npy", np.zeros((0, 3)))
    with pytest.raises(ArrayFileError, match="no samples"):
        load_array(tmp_path / "e.npy", shape_tail=(3,))


def test_npy_non_numeric_and_corrupt(tmp_path):
    np.save(tmp_path / "s.npy", np.array([["a", "b", "c"]]))
    with pytest.raises(ArrayFileError, match="not real numbers"):
        load_array(tmp_path / "s.npy", shape_tail=(3,))
    np.save(tmp_path / "c.npy", np.zeros((1, 3), dtype=complex))
    with pytest.raises(ArrayFileError, match="not real numbers"):
        load_array(tmp_path / "c.npy", shape_tail=(3,))
    (tmp_path / "bad.npy").write_bytes(b"not an npy file")
    with pytest.raises(ArrayFileError, match="not a readable .npy"):
        load_array(tmp_path / "bad.npy", shape_tail=(3,))


def test_csv_wrong_columns(tmp_path):
    (tmp_path / "a.csv").write_text("1,2,3,4\n")
    with pytest.raises(ArrayFileError, match=r"expected 3 columns per row .*got 4"):
        load_array(tmp_path / "a.csv", shape_tail=(3,))
    (tmp_path / "r.csv").write_text("1,2,3\n1,2\n")
    with pytest.raises(ArrayFileError, match=r"line 2 has 2 columns.*line 1\) has 3"):
        load_array(tmp_path / "r.csv", shape_tail=(3,))
    (tmp_path / "w.csv").write_text("1,2,3,4\n")
    with pytest.raises(ArrayFileError, match="do not fit samples of shape"):
        load_array(tmp_path / "w.csv", shape_tail=(3, None))


def test_csv_non_numeric_and_empty(tmp_path):
    (tmp_path / "h.csv").write_text("x,y,z\n1,2,3\n")
    with pytest.raises(ArrayFileError, match=r"line 1, column 0: 'x' is not a number.*must start with '#'"):
        load_array(tmp_path / "h.csv", shape_tail=(3,))
    (tmp_path / "n.csv").write_text("1,2,3\n4,five,6\n")
    with pytest.raises(ArrayFileError, match=r"line 2, column 1: 'five' is not a number"):
        load_array(tmp_path / "n.csv", shape_tail=(3,))
    (tmp_path / "e.csv").write_text("# only a comment\n")
    with pytest.raises(ArrayFileError, match="no data rows"):
        load_array(tmp_path / "e.csv", shape_tail=(3,))
    (tmp_path / "b.csv").write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(ArrayFileError, match="not a text CSV"):
        load_array(tmp_path / "b.csv", shape_tail=(3,))


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_nonfinite_named(tmp_path, bad):
    (tmp_path / "a.csv").write_text(f"# hdr\n1,2,3\n4,5,{bad}\n")
    with pytest.raises(ArrayFileError, match=r"row 1 \(line 3\), column 2 is -?(nan|inf)"):
        load_array(tmp_path / "a.csv", shape_tail=(3,))
    arr = np.zeros((3, 4, 4))
    arr[2, 1, 3] = float(bad)
    np.save(tmp_path / "p.npy", arr)
    with pytest.raises(ArrayFileError, match=r"row 2, column 7 \(element \[1, 3\]\)"):
        load_array(tmp_path / "p.npy", shape_tail=(4, 4))
    assert np.isnan(load_array(tmp_path / "p.npy", shape_tail=(4, 4), allow_nonfinite=True)).sum() \
        == (bad == "nan")


def test_check_representable_names_row_column_value():
    fmt = FixedFormat(24, 20)  # Q4.20: [-8, 8 - 2**-20]
    ok = np.array([[fmt.max_value, fmt.min_value, 0.0]])
    check_representable(ok, fmt)  # the extremes are representable
    # Half an LSB above max rounds (ties away from zero) to max + 1: out of range.
    arr = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 8.0 - 2**-21], [9.0, 0.0, 0.0]])
    with pytest.raises(ArrayFileError,
                       match=r"input file in\.csv: row 1, column 2 \(z\) = 7\.9999995.* Q4\.20 "
                             r"\[-8\.0, 7\.99999904632568\d*\] \(2 row\(s\) out of range\)"):
        check_representable(arr, fmt, columns=["x", "y", "z"], path="in.csv")
    check_representable(np.array([[8.0 - 2**-20 - 2**-22]]), fmt)  # rounds down to max: fine


def test_underscores_and_booleans_are_refused(tmp_path):
    """float() reads '1_0' as 10 and numpy turns True into 1.0; neither is what a sample file means."""
    (tmp_path / "u.csv").write_text("1,2,3\n1_0,2,3\n")
    with pytest.raises(ArrayFileError, match=r"line 2, column 0: '1_0' is not a number"):
        load_array(tmp_path / "u.csv", shape_tail=(3,))
    np.save(tmp_path / "b.npy", np.array([[True, False, True]]))
    with pytest.raises(ArrayFileError, match="dtype bool holds flags"):
        load_array(tmp_path / "b.npy", shape_tail=(3,))
    np.save(tmp_path / "i.npy", np.array([[1, 0, 1]], dtype=np.int16))
    assert load_array(tmp_path / "i.npy", shape_tail=(3,)).tolist() == [[1.0, 0.0, 1.0]]


def test_representable_rows_and_the_first_value_outside():
    fmt = FixedFormat(8, 4)                    # Q4.4: [-8, 7.9375], LSB 1/16
    arr = np.array([[0.0, 7.9375, -8.0], [7.97, 0.0, 0.0], [0.0, 0.0, -8.02], [1.0, 2.0, 3.0]])
    # 7.97 rounds to 8.0 (outside), -8.02 rounds to -8.0 (inside)
    assert representable_rows(arr, fmt).tolist() == [True, False, True, True]
    assert first_unrepresentable(arr, fmt, columns=["x", "y", "z"]) == "row 1, column 0 (x) = 7.97"
    assert first_unrepresentable(arr[[0, 2, 3]], fmt) is None
    poses = np.zeros((2, 2, 2))
    poses[1, 1, 0] = 100.0
    assert representable_rows(poses, fmt).tolist() == [True, False]
    assert first_unrepresentable(poses, fmt) == "row 1, column 2 = 100.0"
