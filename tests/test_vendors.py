"""Vendor readers: synthetic files in each format (always run) and the real recordings in
../shared/data (or $LIMBTRACK_SHARED_DATA), which skip cleanly when absent."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from limbtrack.errors import MissingColumns, RecordingError, TimeStampError
from limbtrack.io import Recording, read_recording_csv
from limbtrack.vendors import (
    STANDARD_GRAVITY,
    convert_to_csv,
    read_apdm_csv,
    read_openaxes,
    read_xsens_txt,
)

RNG = np.random.default_rng(20240611)
XSENS_COLS = [
    "PacketCounter",
    "SampleTimeFine",
    "Acc_X",
    "Acc_Y",
    "Acc_Z",
    "Gyr_X",
    "Gyr_Y",
    "Gyr_Z",
    "Mag_X",
    "Mag_Y",
    "Mag_Z",
]


def _readings(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Plausible accel (gravity + noise) [m/s^2] and gyro [rad/s], each (n, 3)."""
    accel = np.array([0.3, 9.5, -2.0]) + 0.05 * RNG.standard_normal((n, 3))
    gyro = 0.5 * RNG.standard_normal((n, 3))
    return accel, gyro


def write_xsens(
    path: Path,
    counter,
    accel,
    gyro,
    rate: str | None = "100.0",
    delim="\t",
    acc_unit: str = "",
    gyr_unit: str = "",
) -> Path:
    """An MT Manager export: '//' comments, header, zero-padded counters, empty columns."""
    head = [f"{c} {acc_unit}".strip() if c.startswith("Acc") else c for c in XSENS_COLS]
    head = [f"{c} {gyr_unit}".strip() if c.startswith("Gyr") else c for c in head]
    lines = ["// Start Time: Unknown"]
    if rate is not None:
        lines.append(f"// Update Rate: {rate}Hz")
    lines += ["// Filter Profile: human (46.1)", delim.join(head)]
    for c, a, g in zip(counter, accel, gyro, strict=True):
        cells = [f"{int(c):05d}", ""] + [f"{v:.6f}" for v in (*a, *g)] + ["0.1", "0.2", "0.9"]
        lines.append(delim.join(cells).replace("nan", "NaN"))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_apdm(
    path: Path,
    sensors: dict[str, tuple[np.ndarray, np.ndarray]],
    rate=128,
    time: np.ndarray | None = None,
    units=("m/s^2", "rad/s"),
) -> Path:
    """An APDM CSV: test name, sample rate, LABEL/Quantity/Axis names, units row, data."""
    names, unit_row, columns = [], [], []
    if time is not None:
        names, unit_row, columns = ["Time"], ["s"], [time]
    for label, (accel, gyro) in sensors.items():
        for q, unit, data in zip(
            ("Acceleration", "Angular Velocity"), units, (accel, gyro), strict=True
        ):
            names += [f"{label}/{q}/{a}" for a in "XYZ"]
            unit_row += [unit] * 3
            columns += list(data.T)
        names.append(f"{label}/Temperature/Scalar")
        unit_row.append("deg C")
        columns.append(np.full(len(accel), 22.5))
    lines = ["Test Name:,Synthetic" + "," * (len(names) - 2)]
    if rate is not None:
        lines.append(f"Sample Rate:,{rate},Hz" + "," * (len(names) - 3))
    lines += [",".join(names), ",".join(unit_row)]
    lines += [",".join(f"{v:.9g}" for v in row) for row in np.column_stack(columns)]
    path.write_text("\n".join(lines) + "\n")
    return path


def edit_cell(path: Path, line_no: int, col: int, text: str, delim: str) -> None:
    """Replace the cell at 1-based line ``line_no``, 0-based column ``col``."""
    lines = path.read_text().splitlines()
    cells = lines[line_no - 1].split(delim)
    cells[col] = text
    lines[line_no - 1] = delim.join(cells)
    path.write_text("\n".join(lines) + "\n")


def write_openaxes(path: Path, index, accel, gyro) -> Path:
    lines = [",acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z"]
    lines += [
        ",".join([str(int(i))] + [repr(float(v)) for v in (*a, *g)])
        for i, a, g in zip(index, accel, gyro, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def assert_round_trip(rec: Recording, tmp_path: Path) -> None:
    out = tmp_path / "round_trip.csv"
    rec.to_csv(out)
    back = read_recording_csv(out, rec.imu_names)
    np.testing.assert_allclose(back.time, rec.time, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(back.gyro, rec.gyro, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(back.accel, rec.accel, rtol=1e-8, atol=1e-12)


# --- Xsens ---------------------------------------------------------------------------------


def test_xsens_values_time_and_rate_from_header(tmp_path):
    accel, gyro = _readings(50)
    p = write_xsens(tmp_path / "MT_01_00B421AF.txt", np.arange(3583, 3633), accel, gyro, "50.0")
    rec = read_xsens_txt({"shank": p})
    assert rec.imu_names == ["shank"] and len(rec) == 50
    np.testing.assert_allclose(rec.time, np.arange(50) / 50.0)
    np.testing.assert_allclose(rec.accel[:, 0], accel, atol=1e-6)
    np.testing.assert_allclose(rec.gyro[:, 0], gyro, atol=1e-6)
    assert_round_trip(rec, tmp_path)


def test_xsens_rate_argument_when_header_has_none(tmp_path):
    accel, gyro = _readings(10)
    p = write_xsens(tmp_path / "a.txt", np.arange(10), accel, gyro, rate=None, delim=",")
    assert read_xsens_txt({"a": p}, rate_hz=60.0).rate_hz == pytest.approx(60.0)
    with pytest.raises(RecordingError, match=r"does not state its sample rate .*pass rate_hz"):
        read_xsens_txt({"a": p})


def test_xsens_rate_argument_contradicting_header(tmp_path):
    accel, gyro = _readings(10)
    p = write_xsens(tmp_path / "a.txt", np.arange(10), accel, gyro, "100.0")
    assert len(read_xsens_txt({"a": p}, rate_hz=100.0)) == 10
    with pytest.raises(RecordingError, match=r"states 100 Hz but rate_hz=50 was given"):
        read_xsens_txt({"a": p}, rate_hz=50.0)


def test_xsens_aligns_files_on_common_packets(tmp_path):
    accel, gyro = _readings(40)
    # Thigh holds packets 100..139 but lost 120; shank holds 110..149.
    keep = np.arange(100, 140) != 120
    a = write_xsens(tmp_path / "thigh.txt", np.arange(100, 140)[keep], accel[keep], gyro[keep])
    b = write_xsens(tmp_path / "shank.txt", np.arange(110, 150), accel, gyro)
    rec = read_xsens_txt({"thigh": a, "shank": b})
    expected = np.setdiff1d(np.arange(110, 140), [120])
    np.testing.assert_allclose(rec.time, (expected - 110) / 100.0)
    np.testing.assert_allclose(rec.accel[:, 0], accel[expected - 100], atol=1e-6)
    np.testing.assert_allclose(rec.accel[:, 1], accel[expected - 110], atol=1e-6)


def test_xsens_counter_wraps_at_16_bits(tmp_path):
    accel, gyro = _readings(12)
    counter = np.arange(65530, 65542) % 65536
    a = write_xsens(tmp_path / "a.txt", counter, accel, gyro)
    # The second IMU's file starts after the wrap, at packet 65536 + 2.
    b = write_xsens(tmp_path / "b.txt", counter[8:], accel[8:], gyro[8:])
    rec = read_xsens_txt({"a": a})
    np.testing.assert_allclose(rec.time, np.arange(12) / 100.0)
    both = read_xsens_txt({"a": a, "b": b})
    np.testing.assert_allclose(both.time, np.arange(4) / 100.0)
    np.testing.assert_allclose(both.accel[:, 0], both.accel[:, 1])


def test_xsens_counter_going_back_is_named(tmp_path):
    accel, gyro = _readings(5)
    p = write_xsens(tmp_path / "a.txt", [10, 11, 12, 12, 13], accel, gyro)
    with pytest.raises(RecordingError, match=r"PacketCounter goes from 12 to 12 at data row 4"):
        read_xsens_txt({"a": p})


def test_xsens_files_without_common_packets(tmp_path):
    accel, gyro = _readings(5)
    a = write_xsens(tmp_path / "a.txt", np.arange(5), accel, gyro)
    b = write_xsens(tmp_path / "b.txt", np.arange(100, 105), accel, gyro)
    with pytest.raises(RecordingError, match=r"share no PacketCounter value"):
        read_xsens_txt({"a": a, "b": b})


def test_xsens_labelled_units_are_converted(tmp_path):
    accel, gyro = _readings(20)
    p = write_xsens(
        tmp_path / "a.txt",
        np.arange(20),
        accel / STANDARD_GRAVITY,
        np.degrees(gyro),
        acc_unit="[g]",
        gyr_unit="(deg/s)",
    )
    rec = read_xsens_txt({"a": p})
    np.testing.assert_allclose(rec.accel[:, 0], accel, atol=1e-5)
    np.testing.assert_allclose(rec.gyro[:, 0], gyro, atol=1e-5)


@pytest.mark.parametrize(
    ("scale_acc", "scale_gyr", "message"),
    [
        (1 / STANDARD_GRAVITY, 1.0, r"looks like g, not m/s\^2"),
        (1.0, 180 / math.pi * 100, r"probably in deg/s"),
    ],
)
def test_xsens_unlabelled_g_or_deg_per_s_is_refused(tmp_path, scale_acc, scale_gyr, message):
    accel, gyro = _readings(20)
    p = write_xsens(tmp_path / "a.txt", np.arange(20), accel * scale_acc, gyro * scale_gyr)
    with pytest.raises(RecordingError, match=message):
        read_xsens_txt({"a": p})


def test_xsens_unknown_unit_is_named(tmp_path):
    accel, gyro = _readings(5)
    p = write_xsens(tmp_path / "a.txt", np.arange(5), accel, gyro, gyr_unit="[rpm]")
    with pytest.raises(RecordingError, match=r"unknown Gyr_X unit 'rpm'; known units: rad/s"):
        read_xsens_txt({"a": p})


def test_xsens_empty_and_nan_cells_are_missing_samples(tmp_path):
    accel, gyro = _readings(6)
    accel[2, 1] = np.nan
    p = write_xsens(tmp_path / "a.txt", np.arange(6), accel, gyro, delim=";")
    edit_cell(p, line_no=9, col=XSENS_COLS.index("Gyr_X"), text="", delim=";")
    rec = read_xsens_txt({"a": p})
    assert np.isnan(rec.accel[2, 0, 1]) and np.isnan(rec.gyro[4, 0, 0])
    assert np.isfinite(rec.accel).sum() == 6 * 3 - 1


def test_xsens_bad_files(tmp_path):
    with pytest.raises(RecordingError, match=r"Xsens file .*nope.txt does not exist"):
        read_xsens_txt({"a": tmp_path / "nope.txt"})
    p = tmp_path / "apdm.csv"
    p.write_text("Test Name:,x\nTime,Upper/Acceleration/X\n")
    with pytest.raises(RecordingError, match=r"line 1 is not an Xsens header \(no PacketCounter"):
        read_xsens_txt({"a": p})
    p.write_text("// Update Rate: 100.0Hz\nPacketCounter\tAcc_X\tAcc_Y\tAcc_Z\n1\t0\t0\t9.8\n")
    with pytest.raises(MissingColumns, match=r"missing column\(s\) Gyr_X, Gyr_Y, Gyr_Z"):
        read_xsens_txt({"a": p})
    accel, gyro = _readings(3)
    p = write_xsens(tmp_path / "a.txt", np.arange(3), accel, gyro)
    edit_cell(p, line_no=6, col=4, text="oops", delim="\t")
    with pytest.raises(RecordingError, match=r"line 6, column 5: 'oops' is not a number"):
        read_xsens_txt({"a": p})
    with pytest.raises(RecordingError, match=r"at least one IMU"):
        read_xsens_txt({})


# --- APDM ----------------------------------------------------------------------------------


def test_apdm_time_column_units_row_and_labels(tmp_path):
    (a1, g1), (a2, g2) = _readings(30), _readings(30)
    time = 0.0075 + np.arange(30) / 128
    p = write_apdm(tmp_path / "imu.csv", {"Upper": (a1, g1), "Lower": (a2, g2)}, time=time)
    rec = read_apdm_csv(p)
    assert rec.imu_names == ["Upper", "Lower"]
    np.testing.assert_allclose(rec.time, time)
    np.testing.assert_allclose(rec.accel[:, 1], a2, rtol=1e-8)
    np.testing.assert_allclose(rec.gyro[:, 0], g1, rtol=1e-8)
    renamed = read_apdm_csv(p, {"Lower": "shank"})
    assert renamed.imu_names == ["shank"]
    np.testing.assert_allclose(renamed.gyro[:, 0], g2, rtol=1e-8)
    assert_round_trip(rec, tmp_path)


def test_apdm_converts_g_and_deg_per_s(tmp_path):
    accel, gyro = _readings(10)
    p = write_apdm(
        tmp_path / "imu.csv",
        {"S": (accel / STANDARD_GRAVITY, np.degrees(gyro))},
        units=("g", "deg/s"),
    )
    rec = read_apdm_csv(p)
    np.testing.assert_allclose(rec.accel[:, 0], accel, rtol=1e-8)
    np.testing.assert_allclose(rec.gyro[:, 0], gyro, rtol=1e-8, atol=1e-12)


def test_apdm_time_from_sample_rate_or_argument(tmp_path):
    accel, gyro = _readings(16)
    p = write_apdm(tmp_path / "imu.csv", {"S": (accel, gyro)}, rate=64)
    np.testing.assert_allclose(read_apdm_csv(p).time, np.arange(16) / 64)
    with pytest.raises(RecordingError, match=r"states 64 Hz but rate_hz=128 was given"):
        read_apdm_csv(p, rate_hz=128)
    q = write_apdm(tmp_path / "norate.csv", {"S": (accel, gyro)}, rate=None)
    with pytest.raises(RecordingError, match=r"does not state its sample rate .*pass rate_hz"):
        read_apdm_csv(q)
    np.testing.assert_allclose(read_apdm_csv(q, rate_hz=32).time, np.arange(16) / 32)


def test_apdm_errors_name_what_is_wrong(tmp_path):
    accel, gyro = _readings(8)
    p = write_apdm(tmp_path / "imu.csv", {"Upper": (accel, gyro), "Lower": (accel, gyro)})
    with pytest.raises(RecordingError, match=r"no APDM sensor 'Middle' .*sensors: Lower, Upper"):
        read_apdm_csv(p, {"Middle": "thigh"})
    bad = write_apdm(tmp_path / "u.csv", {"S": (accel, gyro)}, units=("m/s^2", "rev/min"))
    with pytest.raises(RecordingError, match=r"unknown S/Angular Velocity/X unit 'rev/min'"):
        read_apdm_csv(bad)
    t = write_apdm(tmp_path / "t.csv", {"S": (accel, gyro)}, rate=128, time=np.arange(8) / 100)
    with pytest.raises(RecordingError, match=r"Time column steps at 100 Hz but .* 128 Hz"):
        read_apdm_csv(t)
    f7 = tmp_path / "f7.csv"
    f7.write_text("Format=7,5718,,,Lumbar\nTime,Accelerometer,,,Gyroscope\n,X,Y,Z,X\n")
    with pytest.raises(RecordingError, match=r"'Format=7' layout .* not supported"):
        read_apdm_csv(f7)
    with pytest.raises(RecordingError, match=r"no column names like 'Upper/Acceleration/X'"):
        read_apdm_csv(write_openaxes(tmp_path / "o.csv", [0], accel[:1], gyro[:1]))
    back = write_apdm(tmp_path / "b.csv", {"S": (accel, gyro)}, time=np.r_[0:4, 3:7] / 128.0)
    with pytest.raises(TimeStampError, match=r"data row 5 has time 0.0234375 s after 0.0234375"):
        read_apdm_csv(back)
    with pytest.raises(RecordingError, match=r"APDM file .*missing.csv does not exist"):
        read_apdm_csv(tmp_path / "missing.csv")


# --- OpenAXES ------------------------------------------------------------------------------


def test_openaxes_time_base_and_alignment(tmp_path):
    accel, gyro = _readings(20)
    a = write_openaxes(tmp_path / "radius_adx.csv", np.arange(20), accel, gyro)
    b = write_openaxes(tmp_path / "carpus_adx.csv", np.arange(5, 25), accel, gyro)
    rec = read_openaxes({"radius": a, "carpus": b})
    np.testing.assert_allclose(rec.time, np.arange(5, 20) / 125.0)
    np.testing.assert_allclose(rec.accel[:, 0], accel[5:], rtol=1e-12)
    np.testing.assert_allclose(rec.gyro[:, 1], gyro[:15], rtol=1e-12)
    assert read_openaxes({"radius": a}, rate_hz=100.0).rate_hz == pytest.approx(100.0)


def test_openaxes_errors(tmp_path):
    accel, gyro = _readings(4)
    p = write_openaxes(tmp_path / "r.csv", [0, 1, 1, 2], accel, gyro)
    with pytest.raises(RecordingError, match=r"index goes from 1 to 1 at data row 3"):
        read_openaxes({"r": p})
    p.write_text(",acc_x,acc_y,acc_z,gyr_x\n0,1,2,3,4\n")
    with pytest.raises(MissingColumns, match=r"missing column\(s\) gyr_y, gyr_z; columns"):
        read_openaxes({"r": p})
    with pytest.raises(RecordingError, match=r"rate_hz must be a positive number"):
        read_openaxes({"r": p}, rate_hz=0.0)


# --- convert_to_csv ------------------------------------------------------------------------


def test_convert_each_kind_round_trips(tmp_path):
    accel, gyro = _readings(25)
    xs = [
        write_xsens(tmp_path / f"MT_012005D6_031-000_{d}.txt", np.arange(25), accel, gyro)
        for d in ("00B421AF", "00B4227B")
    ]
    rec = convert_to_csv("xsens", xs, tmp_path / "x.csv")
    assert rec.imu_names == ["00B421AF", "00B4227B"]
    back = read_recording_csv(tmp_path / "x.csv", rec.imu_names)
    np.testing.assert_allclose(back.accel, rec.accel, rtol=1e-9)

    rec = convert_to_csv("XSENS", xs, tmp_path / "x.csv", names=["shank", "thigh"])
    assert read_recording_csv(tmp_path / "x.csv", ["thigh"]).imu_names == ["thigh"]

    ap = write_apdm(tmp_path / "imu.csv", {"Upper": (accel, gyro), "Lower": (accel, gyro)})
    rec = convert_to_csv("apdm", [ap], tmp_path / "a.csv", names=["Lower=shank", "Upper"])
    assert rec.imu_names == ["shank", "Upper"]
    back = read_recording_csv(tmp_path / "a.csv", ["shank", "Upper"])
    np.testing.assert_allclose(back.time, np.arange(25) / 128)

    oa = write_openaxes(tmp_path / "radius_adx.csv", np.arange(25), accel, gyro)
    rec = convert_to_csv("openaxes", [oa], tmp_path / "o.csv")
    assert rec.imu_names == ["radius"] and rec.rate_hz == pytest.approx(125.0)
    np.testing.assert_allclose(read_recording_csv(tmp_path / "o.csv", ["radius"]).gyro, rec.gyro)


def test_convert_user_mistakes(tmp_path):
    accel, gyro = _readings(5)
    x = write_xsens(tmp_path / "a_00B421AF.txt", np.arange(5), accel, gyro)
    ap = write_apdm(tmp_path / "imu.csv", {"Upper": (accel, gyro)})
    out = tmp_path / "out.csv"
    with pytest.raises(RecordingError, match=r"unknown input kind 'vicon'; kinds: apdm, openaxes"):
        convert_to_csv("vicon", [x], out)
    with pytest.raises(RecordingError, match=r"2 file\(s\) but 1 name\(s\)"):
        convert_to_csv("xsens", [x, x], out, names=["thigh"])
    with pytest.raises(RecordingError, match=r"IMU names must be unique; repeated: thigh"):
        convert_to_csv("xsens", [x, x], out, names=["thigh", "thigh"])
    with pytest.raises(RecordingError, match=r"IMU name 'a,b' must be non-empty, without commas"):
        convert_to_csv("xsens", [x], out, names=["a,b"])
    with pytest.raises(RecordingError, match=r"convert apdm takes one CSV .*got 2"):
        convert_to_csv("apdm", [ap, ap], out)
    with pytest.raises(RecordingError, match=r"no APDM sensor 'upper' .*sensors: Upper"):
        convert_to_csv("apdm", [ap], out, names=["upper"])
    with pytest.raises(RecordingError, match=r"output .* is also an input"):
        convert_to_csv("xsens", [x], x)
    with pytest.raises(RecordingError, match=r"no input file given"):
        convert_to_csv("openaxes", [], out)
    with pytest.raises(RecordingError, match=r"cannot write recording"):
        convert_to_csv("xsens", [x], tmp_path / "no_such_dir" / "out.csv")
    assert not out.exists()


# --- real recordings (../shared/data) ------------------------------------------------------


def shared(*parts: str) -> Path:
    root = os.environ.get("LIMBTRACK_SHARED_DATA")
    base = Path(root) if root else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    path = base.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real recording {path} not available")
    return path


def accel_norm(rec: Recording, k: int, rows: slice = slice(None)) -> np.ndarray:
    return np.linalg.norm(rec.accel[rows, k], axis=1)


def test_real_xsens_thigh_and_shank(tmp_path):
    folder = shared("opensim_xsens")
    rec = read_xsens_txt(
        {
            "thigh": folder / "MT_012005D6_031-000_00B4227B.txt",
            "shank": folder / "MT_012005D6_031-000_00B421AF.txt",
        }
    )
    assert len(rec) == 3369 and rec.rate_hz == pytest.approx(100.0)
    assert np.all(np.diff(rec.time) > 0) and rec.time[-1] == pytest.approx(33.68)
    rest = slice(0, 100)  # the first second is still: |gyro| ~ 0.03 rad/s
    assert np.linalg.norm(rec.gyro[rest], axis=2).mean() < 0.05
    assert accel_norm(rec, 0, rest).mean() == pytest.approx(9.75, abs=0.05)
    assert accel_norm(rec, 1, rest).mean() == pytest.approx(9.81, abs=0.05)
    # Gravity at rest in each IMU's axes: thigh +y up (tilted to -z), shank mostly -z up.
    np.testing.assert_allclose(rec.accel[rest, 0].mean(0), [0.0, 9.0, -3.7], atol=0.2)
    np.testing.assert_allclose(rec.accel[rest, 1].mean(0), [2.9, 5.3, -7.7], atol=0.2)
    peak = np.abs(rec.gyro).max(axis=(0, 2))
    assert np.all((peak > 1.0) & (peak < 10.0))  # rad/s; deg/s would be ~57x larger
    assert_round_trip(rec, tmp_path)


def test_real_apdm_pendulum(tmp_path):
    rec = read_apdm_csv(shared("opensim_apdm", "imuData01.csv"))
    assert rec.imu_names == ["Static", "Upper", "Middle", "Lower"]
    assert len(rec) == 1024 and rec.rate_hz == pytest.approx(128.0, rel=1e-4)
    assert np.all(np.diff(rec.time) > 0) and rec.time[0] == pytest.approx(0.007457625)
    static = accel_norm(rec, 0)
    assert np.median(static) == pytest.approx(9.80, abs=0.03)
    assert np.abs(rec.gyro[:, 0]).max() < 0.05
    for k in range(4):
        assert accel_norm(rec, k, slice(0, 50)).mean() == pytest.approx(9.8, abs=0.12)
    peak = np.abs(rec.gyro[:, 1:]).max(axis=(0, 2))
    assert np.all((peak > 1.0) & (peak < 15.0))
    assert_round_trip(rec, tmp_path)
    out = tmp_path / "apdm.csv"
    convert_to_csv(
        "apdm",
        [str(shared("opensim_apdm", "imuData01.csv"))],
        out,
        names=["Upper=upper", "Lower=lower"],
    )
    assert read_recording_csv(out, ["upper", "lower"]).imu_names == ["upper", "lower"]


def test_real_openaxes_circle_100(tmp_path):
    folder = shared("openaxes_ur5", "synced_imu", "circle-100")
    rec = read_openaxes({"radius": folder / "radius_adx.csv", "carpus": folder / "carpus_adx.csv"})
    assert len(rec) == 5858 and rec.rate_hz == pytest.approx(125.0)
    assert np.all(np.diff(rec.time) > 0)
    truth = shared("openaxes_ur5", "groundtruth", "robot-circle-100", "radius.csv")
    time_us = np.loadtxt(truth, delimiter=",", skiprows=1, usecols=0)
    np.testing.assert_allclose(rec.time, (time_us - time_us[0]) * 1e-6, atol=1e-9)
    rest = slice(0, 100)  # the robot starts moving after ~115 samples
    for k in range(2):
        assert accel_norm(rec, k, rest).mean() == pytest.approx(9.4, abs=0.15)  # 4 % low
    assert np.linalg.norm(rec.gyro, axis=2).max() < 1.1
    assert_round_trip(rec, tmp_path)


def test_real_xsens_convert_default_names(tmp_path):
    files = sorted(shared("opensim_xsens").glob("MT_012005D6_031-000_*.txt"))
    rec = convert_to_csv("xsens", [str(f) for f in files], tmp_path / "knee.csv")
    assert rec.imu_names == ["00B421AF", "00B4227B"]
    back = read_recording_csv(tmp_path / "knee.csv", rec.imu_names)
    assert len(back) == 3369
    with pytest.raises(RecordingError, match=r"states 100 Hz but rate_hz=120 was given"):
        convert_to_csv("xsens", [str(f) for f in files], tmp_path / "k.csv", rate_hz=120)
