"""Recording CSVs in, estimates CSVs out, and the errors a malformed file gets."""

from __future__ import annotations

import numpy as np
import pytest

from limbtrack.errors import MissingColumns, RecordingError, TimeStampError
from limbtrack.io import (
    EstimatesWriter,
    imu_columns,
    iter_recording_csv,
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
    with pytest.raises(MissingColumns, match=r"missing column\(s\) time"):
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
        w.write(np.array([0.0, 0.01]), np.hstack([np.ones((2, 2)), np.full((2, 2), 0.1)]), np.array([0, 3]))
    cols = read_estimates_csv(tmp_path / "e.csv")
    assert list(cols) == ["time", "a", "b", "a_std", "b_std", "flags"]
    assert np.allclose(cols["a_std"], 0.1) and list(cols["flags"]) == [0, 3]
