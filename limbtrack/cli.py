"""The ``limbtrack`` command: thin argument parsing over the public API.

Commands: ``demo`` (the paper's experiment), ``track`` (a recording CSV -> joint angles),
``batch`` (many recordings on a Dask cluster),
``convert`` (vendor exports -> a recording CSV), ``view`` (a 3-D replay of estimates in the
browser), ``inspect`` (a URDF's joints and frames, to choose ``--joints`` and ``--imu``) and ``models``
(the URDFs limbtrack can find by name). A user's mistake ends in one line on stderr,
``limbtrack: error: ...``, and exit status 1 (2 for malformed arguments); no traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from limbtrack import __version__
from limbtrack.errors import LimbtrackError

if TYPE_CHECKING:
    from limbtrack.pipeline import InputOptions
    from limbtrack.tracker import FilterSettings, Tracker

# Options whose values may start with "-" (negative numbers): "--gravity -9.81,0,0" works.
_VALUE_OPTIONS = ("--gravity", "--initial", "--reference")


class UsageError(LimbtrackError):
    """A command-line value that does not parse."""


def _parse_floats(text: str, count: int, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count or not all(map(math.isfinite, values)):
        raise UsageError(f"{what} must be {count} comma-separated numbers, got {text!r}")
    return values


def _parse_assignments(text: str, what: str) -> dict[str, float]:
    """``J1=0.5,J2=-1`` -> {"J1": 0.5, "J2": -1.0}."""
    what_kind = "LINK=M" if what == "--segment" else "JOINT=RAD"
    out: dict[str, float] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name.strip() or not math.isfinite(number):
            raise UsageError(
                f"{what} must look like {what_kind},{what_kind}; got {item!r} in {text!r}"
            )
        out[name.strip()] = number
    return out


def _parse_imus(specs: Sequence[str]) -> dict:
    from limbtrack.limb import ImuSite

    imus: dict = {}
    for spec in specs:
        name, sep, where = spec.partition("=")
        if not sep or not name.strip() or not where.strip():
            raise UsageError(
                f"--imu must be NAME=FRAME or NAME=PARENT_LINK@x,y,z[,roll,pitch,yaw], got {spec!r}"
            )
        if name.strip() in imus:
            raise UsageError(f"--imu {name.strip()!r} given twice")
        imus[name.strip()] = ImuSite.parse(where)
    return imus


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _add_tracking_options(p: argparse.ArgumentParser) -> None:
    """Options of the limb, the filter and the input, shared by track and batch."""
    p.add_argument(
        "--urdf",
        required=True,
        metavar="LIMB.urdf",
        help="URDF file or model name (see 'limbtrack models')",
    )
    p.add_argument(
        "--imu",
        action="append",
        required=True,
        metavar="NAME=FRAME",
        help="an IMU: NAME=FRAME (a link or fixed-joint child whose axes are the sensor's) or "
        "NAME=PARENT_LINK@x,y,z[,roll,pitch,yaw] (metres, radians, in the parent frame); repeat per IMU",
    )
    p.add_argument(
        "--joints",
        metavar="J1,J2,...",
        help="joints to track (default: every joint between the root and the IMUs); others are locked",
    )
    p.add_argument(
        "--reference",
        metavar="J=RAD,...",
        help="angles at which untracked joints are locked (default 0)",
    )
    p.add_argument(
        "--gravity",
        default="0,0,-9.81",
        metavar="GX,GY,GZ",
        help="gravity in the URDF root frame [m/s^2] (default: 0,0,-9.81)",
    )
    p.add_argument(
        "--gyro-noise",
        type=_positive,
        metavar="RAD_S",
        help="gyro noise std per sample [rad/s] (default: 0.03, for skin-mounted sensors; give the datasheet value for rigs and simulations)",
    )
    p.add_argument(
        "--accel-noise",
        type=_positive,
        metavar="M_S2",
        help="accelerometer noise std per sample [m/s^2] (default: 0.3)",
    )
    p.add_argument(
        "--initial", metavar="J=RAD,...", help="known joint angles at the first sample [rad]"
    )
    p.add_argument(
        "--engine",
        choices=("fast", "filterpy"),
        default="fast",
        help="estimator engine (default: fast)",
    )
    p.add_argument("--no-gyro-bias", action="store_true", help="do not estimate gyro biases")
    p.add_argument("--no-joint-limits", action="store_true", help="ignore the URDF joint limits")
    p.add_argument(
        "--limit-margin",
        type=float,
        default=0.0,
        metavar="RAD",
        help="relax every joint limit by RAD (default 0)",
    )
    p.add_argument(
        "--smooth",
        action="store_true",
        help="Rauch-Tung-Striebel smoothing (offline: each estimate also uses later samples)",
    )
    p.add_argument(
        "--calibrate-mounting",
        action="store_true",
        help="estimate each IMU's mounting rotation and offset on its segment (best with --initial)",
    )
    p.add_argument("--accel-bias", action="store_true", help="also estimate accelerometer biases")
    p.add_argument(
        "--no-zupt", action="store_true", help="no zero-velocity updates while the limb is at rest"
    )
    p.add_argument(
        "--gyro-unit",
        choices=("rad/s", "deg/s"),
        default="rad/s",
        help="unit of the gyro columns (default rad/s)",
    )
    p.add_argument(
        "--accel-unit",
        choices=("m/s2", "g"),
        default="m/s2",
        help="unit of the accelerometer columns (default m/s2)",
    )
    p.add_argument(
        "--gyro-range",
        type=_positive,
        metavar="RAD_S",
        help="gyro full-scale range [rad/s]: readings there are saturated (default: detect flat tops)",
    )
    p.add_argument(
        "--accel-range",
        type=_positive,
        metavar="M_S2",
        help="accelerometer full-scale range [m/s^2]",
    )
    p.add_argument(
        "--no-unit-check",
        action="store_true",
        help="do not refuse readings that look like deg/s or g",
    )
    p.add_argument(
        "--height",
        type=_positive,
        metavar="M",
        help="scale the model to a subject of this body height [m] (shipped models are built for 1.75 m)",
    )
    p.add_argument(
        "--segment",
        action="append",
        metavar="LINK=M",
        help="scale one segment to its measured length [m] (repeatable; see limbtrack.scaling)",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar (default: on a terminal)",
    )


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="limbtrack",
        description="Joint angles of human limbs from wearable IMUs (URDF-driven UKF).",
    )
    parser.add_argument("--version", action="version", version=f"limbtrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    demo = sub.add_parser(
        "demo",
        help="the paper's synthetic elbow/forearm experiment",
        description="Simulate 5 minutes of elbow/forearm motion at 100 Hz with one wrist IMU, "
        "track it with the UKF, and compare the RMSE per joint with the paper's 2.1/3.1 deg. "
        "Writes DIR/summary.json, DIR/angles.csv and DIR/figure.png.",
    )
    demo.add_argument(
        "--out",
        default="limbtrack-demo",
        metavar="DIR",
        help="output folder (default: %(default)s)",
    )
    demo.add_argument(
        "--duration",
        type=_positive,
        default=300.0,
        metavar="S",
        help="seconds of motion (default: 300)",
    )
    demo.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    demo.add_argument(
        "--engine",
        choices=("fast", "filterpy"),
        default="fast",
        help="estimator engine (default: fast)",
    )

    track = sub.add_parser(
        "track",
        help="joint angles from a recording CSV",
        description="Track joint angles from IMU readings. RECORDING.csv has a header row, a "
        "'time' column [s] and per IMU NAME the columns NAME_gyr_x,NAME_gyr_y,NAME_gyr_z "
        "[rad/s] and NAME_acc_x,NAME_acc_y,NAME_acc_z [m/s^2], in the IMU's axes. "
        "ESTIMATES.csv gets 'time', one column per tracked joint [rad], JOINT_std [rad] "
        "(1-sigma) and 'flags', one row per input row, written as it is computed.",
    )
    track.add_argument("recording", metavar="RECORDING.csv")
    track.add_argument(
        "--out",
        required=True,
        metavar="ESTIMATES.csv",
        help="the estimates to write: a CSV, or an OpenSim motion if it ends in .mot or .sto",
    )
    track.add_argument(
        "--format",
        choices=("csv", "mot", "sto"),
        help="format of --out (default: from its suffix, csv otherwise); mot/sto: OpenSim "
        "coordinates in degrees (metres if prismatic)",
    )
    track.add_argument(
        "--orientations",
        metavar="FILE.sto",
        help="also write every IMU segment's estimated orientation as an OpenSense quaternion table",
    )
    _add_tracking_options(track)

    batch = sub.add_parser(
        "batch",
        help="many recordings, one per worker, on a Dask cluster",
        description="Track many recordings of the same limb, one per worker on Dask's distributed "
        "scheduler (pip install 'limbtrack[batch]'): a local cluster on all cores by default, or "
        "the cluster at --scheduler. Each RECORDING.csv gets OUT_DIR/<name>_angles.csv. A failed "
        "recording is reported and the others still finish; the exit status is 1 if any failed.",
    )
    batch.add_argument("recordings", nargs="+", metavar="RECORDING.csv")
    batch.add_argument(
        "--out-dir", required=True, metavar="DIR", help="folder for the estimates CSVs"
    )
    batch.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786"
    )
    batch.add_argument(
        "--workers", type=int, metavar="N", help="local workers (default: one per core)"
    )
    _add_tracking_options(batch)

    convert = sub.add_parser(
        "convert",
        help="vendor IMU exports (Xsens, APDM, OpenAXES) -> a recording CSV",
        description="Convert vendor exports into limbtrack's recording CSV. xsens: one MT Manager "
        ".txt per IMU (--names gives one IMU name per file); apdm: one CSV with every sensor "
        "(--names LABEL or LABEL=NAME selects and renames sensors); openaxes: one synced_imu CSV "
        "per IMU. Units are converted to rad/s and m/s^2 from the files' own unit labels.",
    )
    convert.add_argument("kind", choices=("xsens", "apdm", "openaxes"))
    convert.add_argument("sources", nargs="+", metavar="FILE")
    convert.add_argument("--out", required=True, metavar="RECORDING.csv")
    convert.add_argument("--names", metavar="N1,N2,...", help="IMU names (see above)")
    convert.add_argument(
        "--rate", type=_positive, metavar="HZ", help="sample rate when the files do not state it"
    )

    inspect = sub.add_parser(
        "inspect",
        help="list a URDF's movable joints and frames",
        description="List the movable joints (type, limits) and the frames of a URDF, "
        "to choose --joints and --imu.",
    )
    inspect.add_argument("urdf", metavar="URDF", help="URDF file or model name")

    view = sub.add_parser(
        "view",
        help="3-D replay of estimates in the browser (pip install 'limbtrack[view]')",
        description="Serve a web page on 127.0.0.1 that replays ESTIMATES.csv on the URDF's limb: "
        "a time slider and play button, the IMU frames as axes, each joint's angle with its "
        "1-sigma. --save writes the motion as one self-contained HTML file instead.",
    )
    view.add_argument("estimates", metavar="ESTIMATES.csv")
    view.add_argument("--urdf", required=True, metavar="LIMB.urdf", help="URDF file or model name")
    view.add_argument(
        "--imu",
        action="append",
        metavar="NAME=FRAME",
        help="IMU frames to draw, as for track (default: the URDF's frames named *imu)",
    )
    view.add_argument(
        "--recording", metavar="REC.csv", help="the recording: its readings are shown per IMU"
    )
    view.add_argument(
        "--gravity",
        default="0,0,-9.81",
        metavar="GX,GY,GZ",
        help="gravity in the URDF root frame, for the up direction (default: 0,0,-9.81)",
    )
    view.add_argument("--port", type=int, default=8080, help="port on 127.0.0.1 (default 8080)")
    view.add_argument(
        "--save", metavar="replay.html", help="write a self-contained HTML replay and exit"
    )

    sub.add_parser(
        "models",
        help="URDF model names limbtrack finds by itself",
        description="List the model names accepted wherever a URDF is expected.",
    )
    return parser


def _cmd_demo(args: argparse.Namespace) -> int:
    from limbtrack.demo import PAPER_RMSE_DEG, run_demo, write_outputs

    print(f"simulating {args.duration:g} s of elbow/forearm motion at 100 Hz, one wrist IMU ...")
    result = run_demo(duration=args.duration, seed=args.seed, engine=args.engine)
    paths = write_outputs(result, args.out)
    print(f"{'joint':<20}{'RMSE [deg]':>12}{'paper [deg]':>13}")
    for name, value in result.rmse_deg.items():
        print(f"{name:<20}{value:>12.2f}{PAPER_RMSE_DEG[name]:>13.1f}")
    print(f"{result.us_per_step:.1f} us per filter step, {result.realtime_factor:.0f}x real time")
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


def _limb_arguments(args: argparse.Namespace) -> dict:
    """Keyword arguments of :class:`~limbtrack.limb.Limb` from the command line."""
    urdf: str | Path = args.urdf
    if args.height is not None or args.segment:
        from limbtrack.scaling import scale_urdf

        segments = _parse_assignments(",".join(args.segment), "--segment") if args.segment else None
        urdf = scale_urdf(args.urdf, height=args.height, segments=segments)
    return {
        "urdf": urdf,
        "imus": _parse_imus(args.imu),
        "joints": [j.strip() for j in args.joints.split(",") if j.strip()] if args.joints else None,
        "reference_pose": _parse_assignments(args.reference, "--reference")
        if args.reference
        else None,
        "gravity": _parse_floats(args.gravity, 3, "--gravity"),
    }


def _settings(args: argparse.Namespace) -> FilterSettings:
    from limbtrack.measurement import SensorNoise
    from limbtrack.tracker import FilterSettings

    defaults = SensorNoise()
    noise = SensorNoise(args.gyro_noise or defaults.gyro, args.accel_noise or defaults.accel)
    return FilterSettings(
        noise=noise,
        engine=args.engine,
        gyro_bias=not args.no_gyro_bias,
        accel_bias=args.accel_bias,
        mounting=args.calibrate_mounting,
        zupt=not args.no_zupt,
        joint_limits=not args.no_joint_limits,
        limit_margin=args.limit_margin,
    )


def _input_options(args: argparse.Namespace) -> InputOptions:
    from limbtrack.pipeline import InputOptions

    return InputOptions(
        args.gyro_unit,
        args.accel_unit,
        args.gyro_range,
        args.accel_range,
        check_units=not args.no_unit_check,
    )


def _cmd_track(args: argparse.Namespace) -> int:
    from limbtrack.limb import Limb
    from limbtrack.opensim import format_for, track_to_files
    from limbtrack.pipeline import track_file
    from limbtrack.tracker import Tracker

    recording, out = Path(args.recording), Path(args.out)
    if not recording.is_file():
        raise LimbtrackError(f"recording {recording} does not exist")
    if out.exists() and out.resolve() == recording.resolve():
        raise LimbtrackError(f"--out {out} is the recording itself; choose another file")
    if args.orientations and Path(args.orientations).resolve() in (
        out.resolve(),
        recording.resolve(),
    ):
        raise LimbtrackError(
            f"--orientations {args.orientations} would overwrite --out or the recording"
        )
    kwargs = _limb_arguments(args)
    limb = Limb(kwargs.pop("urdf"), **kwargs)
    initial = _parse_assignments(args.initial, "--initial") if args.initial else None
    tracker = Tracker(limb, _settings(args), initial)
    for line in _observability_warnings(tracker, initial):
        print(f"limbtrack: warning: {line}", file=sys.stderr)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.format is None and args.orientations is None and format_for(out) == "csv":
        report = track_file(
            tracker,
            recording,
            out,
            progress=args.progress,
            options=_input_options(args),
            smooth=args.smooth,
        )
    else:
        report = track_to_files(
            tracker,
            recording,
            out,
            args.format,
            args.orientations,
            progress=args.progress,
            options=_input_options(args),
            smooth=args.smooth,
        )
    print("\n".join(report.lines()))
    if args.orientations:
        print(f"wrote segment orientations to {args.orientations}")
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from limbtrack.batch import BatchJob, track_many
    from limbtrack.limb import Limb
    from limbtrack.tracker import Tracker

    kwargs = _limb_arguments(args)
    limb = Limb(
        kwargs["urdf"],
        imus=kwargs["imus"],
        joints=kwargs["joints"],
        reference_pose=kwargs["reference_pose"],
        gravity=kwargs["gravity"],
    )  # validates once
    initial = _parse_assignments(args.initial, "--initial") if args.initial else None
    settings = _settings(args)
    for line in _observability_warnings(Tracker(limb, settings, initial), initial):
        print(f"limbtrack: warning: {line}", file=sys.stderr)
    out_dir = Path(args.out_dir)
    stems = [Path(r).stem for r in args.recordings]
    if len(set(stems)) != len(stems):
        raise LimbtrackError(
            "two recordings share a file name; their outputs would collide in --out-dir"
        )
    jobs = [
        BatchJob(
            urdf=kwargs["urdf"],
            imus=kwargs["imus"],
            recording=r,
            out=out_dir / f"{Path(r).stem}_angles.csv",
            joints=kwargs["joints"],
            reference_pose=kwargs["reference_pose"],
            gravity=tuple(kwargs["gravity"]),
            settings=settings,
            initial_pose=initial,
            options=_input_options(args),
            smooth=args.smooth,
        )
        for r in args.recordings
    ]
    results = track_many(
        jobs, scheduler=args.scheduler, n_workers=args.workers, progress=args.progress
    )
    failed = 0
    for res in results:
        if res.ok:
            print(
                f"{res.job.recording}: {res.rows} rows -> {res.job.out} ({res.realtime_factor:.0f}x real time)"
            )
        else:
            failed += 1
            print(f"limbtrack: error: {res.job.recording}: {res.error}", file=sys.stderr)
    print(f"{len(results) - failed} of {len(results)} recordings tracked")
    return 1 if failed else 0


def _observability_warnings(tracker: Tracker, initial: dict[str, float] | None) -> list[str]:
    """Warnings on what the IMUs cannot see; a heading whose joints all start known is fine."""
    report = tracker.observability
    known = set(initial or {})
    out = []
    limb = tracker.limb
    heading_dims = sum(1 for d in report.absolute_unobservable if d.about_gravity)
    missing = [j for j in limb.joint_names if j not in known]
    if missing and tracker.gravity_rank + heading_dims < limb.nv:
        out.append(
            f"the starting pose is ambiguous: at rest the accelerometers fix only "
            f"{tracker.gravity_rank} of the {limb.nv} joint angles, so several poses explain the "
            "first readings and start-up may pick a wrong one. Give the starting pose of every "
            "joint (--initial " + ",".join(f"{j}=RAD" for j in missing) + ")."
        )
    for message in report.messages():
        heading = message.startswith("heading not observable")
        if heading and report.heading_joints and set(report.heading_joints) <= known:
            continue  # the starting pose fixes it; the gyros carry it from there
        out.append(message)
    return out


def _cmd_convert(args: argparse.Namespace) -> int:
    from limbtrack.vendors import convert_to_csv

    names = [n.strip() for n in args.names.split(",")] if args.names else None
    rec = convert_to_csv(args.kind, args.sources, args.out, names=names, rate_hz=args.rate)
    print(
        f"wrote {len(rec)} rows, IMUs {', '.join(rec.imu_names)}, {rec.rate_hz:.1f} Hz, to {args.out}"
    )
    return 0


def _cmd_inspect(args: argparse.Namespace) -> int:
    import pinocchio as pin

    from limbtrack.catalog import find_urdf

    path = find_urdf(args.urdf)
    from limbtrack.limb import _load_full_model

    model, _ = _load_full_model(path)
    print(f"{path}  (robot {model.name!r}, {model.njoints - 1} movable joints)")
    print("movable joints (name, type, limits [rad]):")
    for j in range(1, model.njoints):
        jm = model.joints[j]
        lo = model.lowerPositionLimit[jm.idx_q : jm.idx_q + jm.nq]
        hi = model.upperPositionLimit[jm.idx_q : jm.idx_q + jm.nq]
        limits = f"[{lo[0]:.3f}, {hi[0]:.3f}]" if jm.nq == 1 and abs(lo[0]) < 1e10 else "none"
        print(
            f"  {model.names[j]:<32} {jm.shortname():<28} {limits}  parent: {model.names[model.parents[j]]}"
        )
    print("frames usable as IMU sites (links and fixed-joint children):")
    for f in model.frames:
        if f.type == pin.FrameType.BODY:
            print(f"  {f.name:<32} on joint {model.names[f.parentJoint]}")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from limbtrack.view import _require

    _require()  # before any work: a missing extra is one line naming the fix
    from limbtrack.io import read_header, read_recording_csv
    from limbtrack.limb import Limb
    from limbtrack.opensim import read_estimates
    from limbtrack.view import Replay, default_imus

    columns, table = read_estimates(args.estimates)
    if not columns.joints:
        raise LimbtrackError(f"{args.estimates} has no joint columns (J with J_std)")
    imus = _parse_imus(args.imu) if args.imu else default_imus(args.urdf, columns.joints)
    gravity = _parse_floats(args.gravity, 3, "--gravity")
    limb = Limb(args.urdf, imus=imus, joints=list(columns.joints), gravity=gravity)
    recording = None
    if args.recording:
        names = [c[: -len("_gyr_x")] for c in read_header(args.recording) if c.endswith("_gyr_x")]
        recording = read_recording_csv(args.recording, names)
    if args.save:  # a server on a free port only to serialise the scene: keep it quiet
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            replay = Replay(limb, columns, table, args.urdf, recording, port=0)
            path = replay.save_html(args.save)
            replay.stop()
        print(f"wrote {path} ({len(table)} rows); open it in a browser")
        return 0
    replay = Replay(limb, columns, table, args.urdf, recording, port=args.port)
    print(f"replay of {args.estimates} at http://127.0.0.1:{replay.port}/ (Ctrl-C to stop)")
    try:
        replay.serve_forever()
    except KeyboardInterrupt:
        print("replay stopped")
    return 0


def _cmd_models(args: argparse.Namespace) -> int:
    from limbtrack.catalog import available_models, find_urdf

    for name in available_models():
        try:
            where = str(find_urdf(name))
        except LimbtrackError as e:
            where = f"(unavailable: {e})"
        print(f"{name:<14} {where}")
    return 0


COMMANDS = {
    "demo": _cmd_demo,
    "track": _cmd_track,
    "batch": _cmd_batch,
    "convert": _cmd_convert,
    "inspect": _cmd_inspect,
    "view": _cmd_view,
    "models": _cmd_models,
}


def _merge_negative_values(argv: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in _VALUE_OPTIONS and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``limbtrack`` command; returns the exit status."""
    args = _build_parser().parse_args(
        _merge_negative_values(list(sys.argv[1:] if argv is None else argv))
    )
    try:
        return COMMANDS[args.command](args)
    except LimbtrackError as e:
        print(f"limbtrack: error: {e}", file=sys.stderr)
        return 1
    except ValueError as e:  # invalid settings from the frozen dataclasses
        print(f"limbtrack: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("limbtrack: interrupted; rows written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
