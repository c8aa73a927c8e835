"""Recording CSVs in, estimates CSVs out, and the errors a malformed file gets."""

from __future__ import annotations

import numpy as np
import pytest

from limbtrack.errors import MissingColumns, OutputError, RecordingError, TimeStampError
from limbtrack.io import (
    EstimatesWriter,
    imu_columns,
    iter_recording_csv,
    prepare_output,
    read_estimates_csv,
    read_recording_csv,
)


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def test_round_trip(tmp_path, elbow_recording):
    rec, _ = elbow_recording
    rec.to_csv(tmp_path / "r.csv")
    back = read_recording_csv(tmp_path / "r.csv", ["wrist"])
    assert np.allclose(back.time, rec.time) and np.allclose(back.gyro, rec.gyro, atol=1e-8)
    assert np.allclose(back.accel, rec.accel, atol=1e-8)


def test_chunks_cover_the_file(tmp_path, elbow_recording):
    rec, _ = elbow_recording
    rec.to_csv(tmp_path / "r.csv")
    chunks = list(iter_recording_csv(tmp_path / "r.csv", ["wrist"], chunk_rows=300))
    assert [len(c) for c in chunks][:2] == [300, 300]
    assert sum(len(c) for c in chunks) == len(rec)
    assert chunks[1].first_row == 300


def test_extra_columns_ignored_and_order_free(tmp_path):
    header = ["wrist_acc_z", "note", "time"] + [
        c for c in imu_columns("wrist") if c != "wrist_acc_z"
    ]
    p = _write(
        tmp_path / "r.csv", header, [[9.8, 7, 0.0, 0, 0, 0, 0, 0], [9.7, 7, 0.01, 0, 0, 0, 0, 0]]
    )
    rec = read_recording_csv(p, ["wrist"])
    assert np.allclose(rec.accel[:, 0, 2], [9.8, 9.7])


def test_empty_cells_are_missing_samples(tmp_path):
    p = _write(
        tmp_path / "r.csv",
        ["time", *imu_columns("w")],
        [[0, 1, 2, 3, 4, 5, 6], [0.01, "", 2, "nan", 4, 5, 6]],
    )
    rec = read_recording_csv(p, ["w"])
    assert np.isnan(rec.gyro[1, 0, 0]) and np.isnan(rec.gyro[1, 0, 2]) and rec.gyro[1, 0, 1] == 2


def test_missing_columns_named(tmp_path):
    p = _write(tmp_path / "r.csv", ["time", *imu_columns("w")[:5]], [[0, 1, 2, 3, 4, 5]])
    with pytest.raises(MissingColumns, match=r"missing column\(s\) w_acc_z; columns present: "):
        read_recording_csv(p, ["w"])
    p2 = _write(tmp_path / "r2.csv", ["t", *imu_columns("w")], [[0, 1, 2, 3, 4, 5, 6]])
    with pytest.raises(MissingColumns, match=r"no 'time' column: give --rate HZ"):
        read_recording_csv(p2, ["w"])


def test_time_must_increase_naming_the_row(tmp_path):
    rows = [[t, 0, 0, 0, 0, 0, 9.8] for t in (0.0, 0.01, 0.02, 0.02, 0.03)]
    p = _write(tmp_path / "r.csv", ["time", *imu_columns("w")], rows)
    with pytest.raises(TimeStampError, match=r"data row 4 has time 0.02 s after 0.02 s"):
        read_recording_csv(p, ["w"])
    rows[3][0] = 0.005
    p = _write(tmp_path / "r.csv", ["time", *imu_columns("w")], rows)
    with pytest.raises(TimeStampError, match=r"data row 4 has time 0.005 s after 0.02 s"):
        read_recording_csv(p, ["w"])


def test_non_numeric_cell_named(tmp_path):
    p = _write(
        tmp_path / "r.csv",
        ["time", *imu_columns("w")],
        [[0, 1, 2, 3, 4, 5, 6], [0.01, 1, "abc", 3, 4, 5, 6]],
    )
    with pytest.raises(RecordingError, match=r"data row 2, column 3: 'abc' is not a number"):
        read_recording_csv(p, ["w"])


def test_missing_empty_and_headless_files(tmp_path):
    with pytest.raises(RecordingError, match="does not exist"):
        read_recording_csv(tmp_path / "none.csv", ["w"])
    (tmp_path / "e.csv").write_text("")
    with pytest.raises(RecordingError, match="is empty"):
        read_recording_csv(tmp_path / "e.csv", ["w"])
    _write(tmp_path / "h.csv", ["time", *imu_columns("w")], [])
    (tmp_path / "h.csv").write_text("time," + ",".join(imu_columns("w")) + "\n")
    with pytest.raises(RecordingError, match="no data rows"):
        read_recording_csv(tmp_path / "h.csv", ["w"])


def test_estimates_writer_round_trip(tmp_path):
    with EstimatesWriter(tmp_path / "e.csv", ["a", "b", "a_std", "b_std"]) as w:
        w.write(
            np.array([0.0, 0.01]),
            np.hstack([np.ones((2, 2)), np.full((2, 2), 0.1)]),
            np.array([0, 3]),
        )
    cols = read_estimates_csv(tmp_path / "e.csv")
    assert list(cols) == ["time", "a", "b", "a_std", "b_std", "flags"]
    assert np.allclose(cols["a_std"], 0.1) and list(cols["flags"]) == [0, 3]


HEADER = ["time", *imu_columns("w")]


def test_excel_bom_comments_and_leading_empty_rows(tmp_path):
    """Excel's "CSV UTF-8" BOM, '#' lines anywhere, blank lines and empty rows before the
    header and before the readings begin; line numbers in errors are the file's."""
    text = (
        "\ufeff# exported by some logger\n"
        "\n"
        ",,,\n"
        "# rate: 100 Hz\n" + ",".join(HEADER) + "\n" + ",,,,,,\n" * 5 + "0.00,1,2,3,4,5,6\n"
        "# a comment between readings\n"
        "0.01,1,2,3,4,5,7\n"
        "\n"
        "0.02,1,2,3,4,5,8\n"
        ",,,,,,\n"
    )
    (tmp_path / "r.csv").write_text(text, encoding="utf-8")
    rec = read_recording_csv(tmp_path / "r.csv", ["w"])
    assert np.allclose(rec.time, [0.0, 0.01, 0.02]) and np.allclose(rec.accel[:, 0, 2], [6, 7, 8])
    # the same file with a time stamp going back on line 15 (data row 3)
    (tmp_path / "b.csv").write_text(text.replace("0.02,", "0.005,"), encoding="utf-8")
    with pytest.raises(
        TimeStampError, match=r"data row 3 has time 0.005 s after 0.01 s \(line 15 "
    ):
        read_recording_csv(tmp_path / "b.csv", ["w"])


@pytest.mark.parametrize(
    "sep, decimal",
    [(";", ","), (";", "."), ("\t", "."), (", ", ".")],
    ids=["excel-de", "semicolon", "tab", "comma-space"],
)
def test_other_separators_and_decimal_commas(tmp_path, sep, decimal):
    """Excel where the comma is the decimal separator writes ';' between cells and '1,5'
    for 1.5; other tools write tabs. Read the same as the plain CSV, empty rows included."""
    rows = [[0.0, 0.01, -0.02, 0.5, 1.25, 9.5], [0.01, 0.02, -0.03, 0.5, 1.5, 9.75]]
    lines = [sep.join(HEADER), sep.join([""] * 7)]
    for k, r in enumerate(rows):
        cells = [f"{0.01 * k:g}"] + [f"{v:g}" for v in r]
        lines.append(sep.join(c.replace(".", decimal) for c in cells))
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    rec = read_recording_csv(tmp_path / "r.csv", ["w"])
    np.testing.assert_allclose(rec.time, [0.0, 0.01])
    np.testing.assert_allclose(rec.gyro[:, 0], np.array(rows)[:, :3])
    np.testing.assert_allclose(rec.accel[:, 0], np.array(rows)[:, 3:])
    # a cell that is not a number is still named
    (tmp_path / "b.csv").write_text(
        "\n".join(lines[:3] + [lines[3].replace("9" + decimal + "75", "x")]) + "\n"
    )
    with pytest.raises(RecordingError, match=r"data row 2, column 7: 'x' is not a number"):
        read_recording_csv(tmp_path / "b.csv", ["w"])


def test_hash_inside_a_line_is_data_not_a_comment(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("note," + ",".join(HEADER) + "\ntrial #3,0,1,2,3,4,5,6\n#3,0.01,1,2,3,4,5,7\n")
    rec = read_recording_csv(p, ["w"])  # the second row is a comment: it starts with '#'
    assert len(rec) == 1 and rec.accel[0, 0, 2] == 6


def test_bytes_that_are_not_utf8(tmp_path):
    """A latin-1 note in an ignored column is harmless; in a read column the cell is named."""
    rows = [b"0.00,1,2,3,4,5,6,Bewegung \xe4\xf6", b"0.01,1,2,3,4,5,7,M\xfcller"]
    head = (",".join(HEADER) + ",note").encode()
    (tmp_path / "l1.csv").write_bytes(b"\n".join([head, *rows]) + b"\n")
    rec = read_recording_csv(tmp_path / "l1.csv", ["w"])
    assert np.allclose(rec.accel[:, 0, 2], [6, 7])
    bad = b"\n".join([head, rows[0], b"0.01,1,2\xb0,3,4,5,7,x"]) + b"\n"
    (tmp_path / "l2.csv").write_bytes(bad)
    with pytest.raises(RecordingError, match=r"l2.csv: data row 2, column 3: '2\ufffd' is not a"):
        read_recording_csv(tmp_path / "l2.csv", ["w"])


def test_utf16_with_bom_is_read_and_without_is_refused(tmp_path):
    text = ",".join(HEADER) + "\n0,1,2,3,4,5,6\n0.01,1,2,3,4,5,7\n"
    (tmp_path / "u16.csv").write_text(text, encoding="utf-16")
    assert len(read_recording_csv(tmp_path / "u16.csv", ["w"])) == 2
    (tmp_path / "le.csv").write_bytes(text.encode("utf-16-le"))
    with pytest.raises(RecordingError, match=r"le.csv looks like UTF-16 .* save it as CSV UTF-8"):
        read_recording_csv(tmp_path / "le.csv", ["w"])


def test_rows_before_a_bad_row_are_yielded_before_the_error(tmp_path, elbow_recording):
    rec, _ = elbow_recording
    rec.to_csv(tmp_path / "r.csv")
    lines = (tmp_path / "r.csv").read_text().splitlines()
    lines[1500] = lines[1500].replace(",", ",oops,", 1)  # data row 1500, in the second chunk
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    got = []
    with pytest.raises(RecordingError, match=r"data row 1500, column 2: 'oops' is not a number"):
        for chunk in iter_recording_csv(tmp_path / "r.csv", ["wrist"], chunk_rows=1000):
            got.append(len(chunk))
    assert got == [1000, 499]


def test_rate_instead_of_a_time_column(tmp_path):
    header = imu_columns("w")
    rows = [[1, 2, 3, 4, 5, 6], [1, 2, 3, 4, 5, 7], ["", "", "", "", "", ""], [1, 2, 3, 4, 5, 9]]
    p = _write(tmp_path / "r.csv", header, [[""] * 6] * 2 + rows + [[""] * 6])
    rec = read_recording_csv(p, ["w"], rate_hz=40)
    # leading and trailing empty rows are skipped, the one between readings is a missing sample
    assert np.allclose(rec.time, [0, 0.025, 0.05, 0.075]) and np.isnan(rec.accel[2, 0, 2])
    assert np.allclose(rec.accel[[0, 1, 3], 0, 2], [6, 7, 9])
    chunks = list(iter_recording_csv(p, ["w"], chunk_rows=3, rate_hz=40))
    assert np.allclose(np.concatenate([c.time for c in chunks]), rec.time)
    with pytest.raises(MissingColumns, match=r"r.csv: no 'time' column: give --rate HZ"):
        read_recording_csv(p, ["w"])
    q = _write(tmp_path / "t.csv", HEADER, [[0, 1, 2, 3, 4, 5, 6]])
    with pytest.raises(RecordingError, match=r"has a 'time' column and a rate of 40 Hz was given"):
        read_recording_csv(q, ["w"], rate_hz=40)
    for bad in (0, -1, float("nan"), 1e200):
        with pytest.raises(ValueError, match=r"rate_hz must be a sampling rate in \(0, 1e\+06\]"):
            read_recording_csv(p, ["w"], rate_hz=bad)


def test_ring_recording_without_time_column(shared_data):
    """The RING chain's IMU file: two '#' lines, no time column, 40 Hz, magnetometers too."""
    path = shared_data / "ring_chain" / "trial1" / "imu_rigid.csv"
    if not path.is_file():
        pytest.skip(f"{path} is not available")
    rec = read_recording_csv(path, ["seg1", "seg3"], rate_hz=40)
    assert len(rec) == 2650 and rec.rate_hz == pytest.approx(40.0)
    assert 9.0 < np.median(np.linalg.norm(rec.accel[:, 0], axis=1)) < 10.5  # m/s^2 at rest
    first = next(iter_recording_csv(path, ["seg1"], rate_hz=40))
    assert np.allclose(first.time[:3], [0, 0.025, 0.05])
    with pytest.raises(MissingColumns, match="no 'time' column: give --rate HZ"):
        read_recording_csv(path, ["seg1"])


def test_writer_refuses_a_device_and_leaves_it(tmp_path):
    """A device node made in tmp_path stands in for /dev/full (which the writer would
    otherwise fill or replace): refused by name before anything is written."""
    import os
    import stat

    device = tmp_path / "full"
    try:
        os.mknod(device, 0o666 | stat.S_IFCHR, os.makedev(1, 7))  # /dev/full's numbers
    except PermissionError:
        pytest.skip("making a device node needs root")
    with pytest.raises(OutputError, match=r"estimates .*full is a character device, not a regular"):
        EstimatesWriter(device, ["a"])
    assert stat.S_ISCHR(os.stat(device).st_mode)


def test_writer_error_mid_run_keeps_the_rows_before(tmp_path, monkeypatch):
    """A write that fails after some chunks: one OutputError; the rows before stay valid."""
    w = EstimatesWriter(tmp_path / "e.csv", ["a", "a_std"])
    w.write(np.array([0.0]), np.ones((1, 2)), np.array([0]))

    def full(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(w._file, "flush", full)
    with pytest.raises(OutputError, match=r"No space left on device \(1 rows written before\)"):
        with w:
            w.write(np.array([0.01]), np.ones((1, 2)), np.array([0]))
    assert list(read_estimates_csv(tmp_path / "e.csv")["time"]) == [0.0]


def test_prepare_output_creates_folders_and_refuses_files_in_the_way(tmp_path):
    out = prepare_output(tmp_path / "a" / "b" / "e.csv")
    assert out.parent.is_dir()
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match=r"cannot create the folder .*f/g for .*: .*f is a file"):
        prepare_output(tmp_path / "f" / "g" / "e.csv")
    with pytest.raises(OutputError, match=r"output .* is the recording itself"):
        prepare_output(tmp_path / "f", [tmp_path / "f"])
