"""The ``limbtrack`` command: thin argument parsing over the public API.

Commands: ``demo`` (the paper's experiment), ``track`` (a recording CSV -> joint angles),
``batch`` (many recordings on a Dask cluster),
``convert`` (vendor exports -> a recording CSV), ``plan`` (where to put the IMUs: the
bound per joint for candidate sets), ``view`` (a 3-D replay of estimates in the browser),
``plot`` (a figure of estimates), ``osim`` (an OpenSim model of the limb),
``inspect`` (a URDF's joints and frames, to choose ``--joints`` and ``--imu``) and ``models``
(the URDFs limbtrack can find by name). A user's mistake ends in one line on stderr,
``limbtrack: error: ...`` (a long one continues on the next lines, indented), and exit
status 1, malformed arguments included; no traceback, no usage dump. Every file a command
writes goes through :mod:`limbtrack.writer`, with the command's inputs named, so that
nothing the command reads and nothing that is not a regular file is ever written over.
Warnings of the libraries underneath (numpy's floating-point warnings, ...) are not shown:
limbtrack says in its own words what the data do.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from limbtrack import __version__
from limbtrack.errors import LimbtrackError, interrupted, noting_interrupts, quiet_libraries

if TYPE_CHECKING:
    from limbtrack.limb import Limb
    from limbtrack.pipeline import InputOptions
    from limbtrack.tracker import FilterSettings, Tracker

# Options whose values may start with "-" (negative numbers): "--gravity -9.81,0,0" works.
_VALUE_OPTIONS = ("--gravity", "--initial", "--reference", "--ranges")


class UsageError(LimbtrackError):
    """A command-line value that does not parse."""


class _Parser(argparse.ArgumentParser):
    """argparse whose mistakes are one line, ``limbtrack: error: ...``, and exit status 1."""

    def error(self, message: str) -> NoReturn:
        message = message.replace("the following arguments are required: ", "missing ")
        command = self.prog.removeprefix("limbtrack").strip()
        where = f"{command}: " if command else ""
        self.exit(1, f"limbtrack: error: {where}{message} (see '{self.prog} --help')\n")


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


def _parse_initial(text: str) -> dict[str, float | tuple[float, float]]:
    """``J1=0.5,J2=-1+-0.01`` -> {"J1": 0.5, "J2": (-1.0, 0.01)}: a starting angle [rad],
    with its accuracy (a std [rad], after ``+-`` or ``±``) when it is stated."""
    out: dict[str, float | tuple[float, float]] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        value = value.replace("±", "+-")
        number, pm, accuracy = value.partition("+-")
        try:
            angle = float(number)
            std = float(accuracy) if pm else math.nan
        except ValueError:
            angle = std = math.nan
        if (
            not sep
            or not name.strip()
            or not math.isfinite(angle)
            or (pm and not (math.isfinite(std) and std > 0))
        ):
            raise UsageError(
                "--initial must look like JOINT=RAD or JOINT=RAD+-STD (a positive std [rad]), "
                f"joined by commas; got {item!r}"
            )
        out[name.strip()] = (angle, std) if pm else angle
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


def _rate(text: str) -> float:
    """A sampling rate [Hz]: above 0 and at most :data:`limbtrack.io.MAX_RATE_HZ`."""
    from limbtrack.io import MAX_RATE_HZ

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value <= MAX_RATE_HZ:  # also refuses nan
        raise argparse.ArgumentTypeError(
            f"expected a sampling rate above 0 and at most {MAX_RATE_HZ:.0f} Hz, got {text!r}"
        )
    return value


def _integer(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: a whole number from ``low`` (to ``high``)."""
    what = f"a whole number from {low}" + (f" to {high}" if high is not None else "")
    if high is None and low == 0:
        what = "a whole number, 0 or more"
    elif high is None and low == 1:
        what = "a whole number, 1 or more"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    return parse


def _not_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number, 0 or more, got {text!r}")
    return value


#: Accepted magnitude of --gravity [m/s^2]: about 9.81 on Earth; far outside is a unit error.
GRAVITY_RANGE = (1.0, 100.0)


def _gravity(text: str) -> list[float]:
    """``--gravity GX,GY,GZ`` [m/s^2], its magnitude within :data:`GRAVITY_RANGE`."""
    values = _parse_floats(text, 3, "--gravity")
    norm = math.sqrt(sum(v * v for v in values))
    lo, hi = GRAVITY_RANGE
    if not lo < norm < hi:
        plain = ",".join(f"{v:g}" for v in values)
        raise UsageError(
            f"--gravity {plain} has magnitude {norm:.3g} m/s^2; give gravity in m/s^2, about "
            "9.81 (0,0,-9.81 for the shipped models)"
        )
    return values


#: Accepted noise levels, one standard deviation per sample: from a navigation-grade sensor
#: to readings that are mostly noise. Outside these the filter's numbers are meaningless.
NOISE_RANGES = {"--gyro-noise": (1e-5, 10.0, "rad/s"), "--accel-noise": (1e-4, 100.0, "m/s^2")}


def _noise(value: float | None, option: str, default: float | None) -> float | None:
    """A noise level from the command line, checked against :data:`NOISE_RANGES`."""
    if value is None:
        return default
    lo, hi, unit = NOISE_RANGES[option]
    if not (lo <= value <= hi):  # also refuses nan
        raise UsageError(
            f"{option} must be between {lo:g} and {hi:g} {unit} "
            f"(one standard deviation per sample), got {value:g}"
        )
    return value


def _add_base_option(p: argparse.ArgumentParser, moving: str) -> None:
    """``--base``: the chain's root; ``moving`` says what ball and floating mean here."""
    p.add_argument(
        "--base",
        choices=("urdf", "fixed", "ball", "floating"),
        default="urdf",
        help=f"the chain's root: as the URDF says (default), fixed, {moving}",
    )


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
        type=float,
        metavar="RAD_S",
        help="gyro noise std per sample [rad/s], 1e-5 to 10 (default: 0.03, for skin-mounted sensors; give the datasheet value for rigs and simulations)",
    )
    p.add_argument(
        "--accel-noise",
        type=float,
        metavar="M_S2",
        help="accelerometer noise std per sample [m/s^2], 1e-4 to 100 (default: 2.0 with a fixed "
        "or ball root, covering its sway and vibration; 0.3 with a floating root, whose linear "
        "acceleration is estimated, or where only lever arms tell joints apart)",
    )
    p.add_argument(
        "--rate",
        type=_rate,
        metavar="HZ",
        help="sampling rate of a recording without a 'time' column: time = row / HZ [s] "
        "(refused for a recording that has one, and when the gyros and accelerometers "
        "disagree with it)",
    )
    p.add_argument(
        "--initial",
        metavar="J=RAD[+-SD],...",
        help="known joint angles at the first sample [rad], each known to SD [rad] (default "
        "5 deg, a posture a person is put in; +-0.002 for encoders or a jig): a turn of an IMU "
        "about that joint is then known to that accuracy",
    )
    _add_base_option(
        p,
        "ball (orientation only) or floating (orientation and linear acceleration; position "
        "is not estimated)",
    )
    p.add_argument("--no-gyro-bias", action="store_true", help="do not estimate gyro biases")
    p.add_argument("--no-joint-limits", action="store_true", help="ignore the URDF joint limits")
    p.add_argument(
        "--limit-margin",
        type=_not_negative,
        default=0.0,
        metavar="RAD",
        help="relax every joint limit by RAD (default 0)",
    )
    p.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="Rauch-Tung-Striebel smoothing, the default for a recording analysed after the "
        "fact: each estimate also uses the samples after it; --no-smooth: the filter alone, "
        "each estimate from the samples up to it, as in real time",
    )
    mount = p.add_mutually_exclusive_group()
    mount.add_argument(
        "--calibrate-mounting",
        action="store_const",
        dest="mounting",
        const=True,
        default="auto",
        help="keep the mounting fitted on the recording's start without judging it on the "
        "readings after it (default: kept only when it predicts them better)",
    )
    mount.add_argument(
        "--no-calibrate-mounting",
        action="store_const",
        dest="mounting",
        const=False,
        help="take the IMU sites as given and exact (a simulation, a machined rig): nothing "
        "fitted, nothing carried in the std",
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
        help="do not refuse readings that look like deg/s or g, or a --rate the readings refute",
    )
    p.add_argument(
        "--no-fit-check",
        action="store_true",
        help="do not check, before tracking, that the readings fit the limb's model (flipped "
        "or swapped axes, wrong units or gravity, noise)",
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
    parser = _Parser(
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
        "Writes DIR/summary.json, DIR/angles.csv and DIR/figure.png, and the data to try: "
        "DIR/recording.csv (the readings tracked), DIR/truth.csv (time, true angles [rad]) and "
        "DIR/elbow_forearm.urdf; prints the 'limbtrack track' command for them.",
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
    demo.add_argument("--seed", type=_integer(0), default=0, help="random seed (default: 0)")

    track = sub.add_parser(
        "track",
        help="joint angles from a recording CSV",
        description="Track joint angles from IMU readings. RECORDING.csv has a header row, a "
        "'time' column [s] (or give --rate) and per IMU NAME the columns NAME_gyr_x,NAME_gyr_y,NAME_gyr_z "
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
    track.add_argument(
        "--coordinate-map",
        metavar="MAP.csv",
        help="rename and rescale the motion's columns for another OpenSim model: a CSV "
        "joint,coordinate,scale,offset, or a shipped map (arm_rajagopal2016, leg_rajagopal2016); "
        "only with a .mot/.sto --out",
    )
    track.add_argument(
        "--plot",
        nargs="?",
        const=True,
        metavar="FIG.png",
        help="also draw the estimates (as 'limbtrack plot'): FIG.png, or ESTIMATES.png beside "
        "--out without a name",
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
        "--workers", type=_integer(1), metavar="N", help="local workers (default: one per core)"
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
        "--rate", type=_rate, metavar="HZ", help="sample rate when the files do not state it"
    )

    inspect = sub.add_parser(
        "inspect",
        help="list a URDF's movable joints and frames",
        description="List the movable joints (type, limits) and the frames of a URDF, "
        "to choose --joints and --imu.",
    )
    inspect.add_argument("urdf", metavar="URDF", help="URDF file or model name")

    plan = sub.add_parser(
        "plan",
        help="where to put the IMUs: the bound on every joint for candidate sets",
        description="Rank sets of candidate IMU sites by the posterior Cramer-Rao bound on each "
        "joint angle (limbtrack.bound: the best any estimator can do with the tracker's process "
        "model and sensor noise), steady-state RMS over a motion; name the joints each set "
        "leaves weak. Without --budget every subset is evaluated (up to 64); --budget N picks N "
        "sites (exhaustive up to 64 subsets, else greedy).",
    )
    _add_plan_options(plan)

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
    view.add_argument(
        "--port", type=_integer(0, 65535), default=8080, help="port on 127.0.0.1 (default 8080)"
    )
    view.add_argument(
        "--save", metavar="replay.html", help="write a self-contained HTML replay and exit"
    )
    _add_base_option(
        view,
        "ball or floating (default: floating when the estimates hold a root_joint the URDF "
        "has not, as track --base floating writes them)",
    )
    view.set_defaults(base=None)

    plot = sub.add_parser(
        "plot",
        help="a figure of estimates: each joint's angle with its +-2 sigma band",
        description="Draw ESTIMATES.csv: one panel per joint, the angle in degrees with its "
        "+-2 sigma band, the rows the tracker flagged shaded red, and the truth dashed with "
        "--truth (a CSV with time and the true angles [rad], as the demo's truth.csv). A ball "
        "joint or a moving root is one panel with its X-Y-Z Euler angles.",
    )
    plot.add_argument("estimates", metavar="ESTIMATES.csv")
    plot.add_argument("--truth", metavar="TRUTH.csv", help="true angles [rad] to draw as well")
    plot.add_argument("--joints", metavar="J1,J2,...", help="joints to draw (default: all)")
    plot.add_argument(
        "--urdf",
        metavar="LIMB.urdf",
        help="the limb's URDF or model name: its prismatic joints are drawn in mm",
    )
    plot.add_argument(
        "--out", metavar="FIG.png", help="the figure (default: ESTIMATES.png beside the estimates)"
    )

    osim = sub.add_parser(
        "osim",
        help="an OpenSim model of the limb on which limbtrack's .mot and .sto fit",
        description="Write an OpenSim model (.osim) of any limb limbtrack tracks: a body per "
        "URDF link with its inertia, a joint per URDF joint (PinJoint, SliderJoint, BallJoint, "
        "FreeJoint for a floating root, WeldJoint for fixed), coordinates named as the columns "
        "of the .mot that 'limbtrack track' writes, ground = the URDF's root frame, and one "
        "frame per IMU named as the columns of its --orientations table. With --motion, the "
        "model's default pose is the motion's first row, so that OpenSense's IMU placer finds "
        "the IMUs where they are.",
    )
    osim.add_argument("--urdf", required=True, metavar="LIMB.urdf", help="URDF file or model name")
    osim.add_argument(
        "--imu",
        action="append",
        required=True,
        metavar="NAME=FRAME",
        help="an IMU, as for track (the same IMUs as the tracked recording); repeat per IMU",
    )
    osim.add_argument("--out", required=True, metavar="LIMB.osim", help="the model to write")
    osim.add_argument(
        "--motion",
        metavar="ESTIMATES",
        help="estimates CSV or .mot written by track: the model's default pose is its first row",
    )
    osim.add_argument("--joints", metavar="J1,J2,...", help="the tracked joints, as for track")
    osim.add_argument("--reference", metavar="J=RAD,...", help="angles of untracked joints")
    osim.add_argument(
        "--gravity", default="0,0,-9.81", metavar="GX,GY,GZ", help="[m/s^2] in the root frame"
    )
    _add_base_option(osim, "ball or floating, as for track")

    sub.add_parser(
        "models",
        help="URDF model names limbtrack finds by itself",
        description="List the model names accepted wherever a URDF is expected.",
    )
    return parser


def _cmd_demo(args: argparse.Namespace) -> int:
    from limbtrack.demo import (
        PAPER_RMSE_DEG,
        check_output_folder,
        next_command,
        run_demo,
        write_outputs,
    )

    check_output_folder(args.out)  # before the computing starts
    from limbtrack import writer
    from limbtrack.demo import output_paths

    writer.check_outputs([(p, kind) for kind, p in output_paths(args.out).items()])
    print(f"simulating {args.duration:g} s of elbow/forearm motion at 100 Hz, one wrist IMU ...")
    result = run_demo(duration=args.duration, seed=args.seed)
    paths = write_outputs(result, args.out)
    print(f"{'joint':<20}{'RMSE [deg]':>12}{'paper [deg]':>13}")
    for name, value in result.rmse_deg.items():
        print(f"{name:<20}{value:>12.2f}{PAPER_RMSE_DEG[name]:>13.1f}")
    print(
        f"{result.us_per_step:.1f} us per filter step, {result.realtime_factor:.0f}x real time "
        f"(start-up fit included; compiling or loading the filter took {result.warm_up:.1f} s "
        "before, once per installation or run)"
    )
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    print("to track the recording it wrote, as you would a real one:")
    print(f"  {next_command(paths)}")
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
        "gravity": _gravity(args.gravity),
        "base": args.base,
    }


def _inputs(**paths: str | Path | None) -> list[tuple[Path, str]]:
    """The files a command reads, as (path, role) for :mod:`limbtrack.writer`: those given
    that exist (a URDF or map given by name: its shipped file)."""
    from limbtrack.catalog import find_coordinate_map, find_urdf

    finders = {"URDF": find_urdf, "coordinate_map": find_coordinate_map}
    out = []
    for role, value in paths.items():
        if value is None or (isinstance(value, str) and "<robot" in value):
            continue
        path = Path(value)
        if not path.exists():
            if role not in finders:
                continue  # a missing input is reported by whatever reads it
            try:
                path = finders[role](value)
            except LimbtrackError:
                continue
        out.append((path, role.replace("_", " ")))
    return out


def _check_initial(
    limb: Limb, initial: dict[str, float | tuple[float, float]] | None, settings: FilterSettings
) -> None:
    """Refuse ``--initial`` angles outside their joint's limits: most often degrees given
    where radians are asked for."""
    for name, item in (initial or {}).items():
        value = item[0] if isinstance(item, tuple) else item
        joint = next((j for j in limb.joints if j.name == name), None)
        if joint is None or joint.is_rotation:
            continue  # the tracker names an unknown joint
        unit = "m" if joint.kind == "prismatic" else "rad"
        lo, hi = joint.lower, joint.upper
        if settings.joint_limits and math.isfinite(lo) and math.isfinite(hi):
            margin = settings.limit_margin
            if lo - margin <= value <= hi + margin:
                continue
            where = f"outside {name}'s limits [{lo:.4g}, {hi:.4g}] {unit}"
        elif abs(value) > 2 * math.pi and unit == "rad":
            where = "more than a full turn"
        else:
            continue
        guess = ""
        if unit == "rad":
            guess = (
                f"; were they degrees? --initial takes radians ({value:g} deg is "
                f"{math.radians(value):.4g} rad)"
            )
        raise UsageError(f"--initial {name}={value:g} is {where}{guess}")


def _settings(args: argparse.Namespace) -> FilterSettings:
    from limbtrack.measurement import SensorNoise
    from limbtrack.tracker import FilterSettings

    defaults = SensorNoise()
    noise = SensorNoise(
        _noise(args.gyro_noise, "--gyro-noise", defaults.gyro),
        _noise(args.accel_noise, "--accel-noise", None),  # None: the limb's default
    )
    return FilterSettings(
        noise=noise,
        gyro_bias=not args.no_gyro_bias,
        accel_bias=args.accel_bias,
        mounting=args.mounting,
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
        rate_hz=args.rate,
        check_fit=not args.no_fit_check,
    )


def _figure_path(plot: str | bool | None, estimates: Path) -> Path | None:
    """``--plot``: its file, or ESTIMATES.png beside the estimates when given no name."""
    if plot is None or plot is False:
        return None
    return estimates.with_suffix(".png") if plot is True else Path(plot)


def _cmd_track(args: argparse.Namespace) -> int:
    from limbtrack import writer
    from limbtrack.coordinate_map import CoordinateMap
    from limbtrack.fit import fit_path
    from limbtrack.io import prepare_output, require_file
    from limbtrack.limb import Limb
    from limbtrack.opensim import format_for, std_motion_path, track_to_files
    from limbtrack.tracker import Tracker

    recording, out = Path(args.recording), Path(args.out)
    require_file(recording)
    settings, options = _settings(args), _input_options(args)
    kind = format_for(out, args.format)
    figure = _figure_path(args.plot, out)
    outputs = [(out, "output"), (fit_path(out), "fit summary")]
    if kind != "csv":
        outputs.append((std_motion_path(out), "1-sigma motion"))
    if args.orientations:
        outputs.append((Path(args.orientations), "--orientations"))
    if figure is not None:
        outputs.append((figure, "--plot"))
    inputs = [
        (recording, "recording"),
        *_inputs(URDF=args.urdf, coordinate_map=args.coordinate_map),
    ]
    writer.check_outputs(outputs, inputs)  # by identity: links to an input are refused
    prepare_output(out, inputs)  # before any computing: the inputs stay untouched
    if args.coordinate_map and kind == "csv":
        raise UsageError(
            "--coordinate-map renames the columns of an OpenSim motion: give --out NAME.mot "
            "(or --format mot)"
        )
    cmap = CoordinateMap.read(args.coordinate_map) if args.coordinate_map else None
    kwargs = _limb_arguments(args)
    limb = Limb(kwargs.pop("urdf"), **kwargs)
    initial = _parse_initial(args.initial) if args.initial else None
    _check_initial(limb, initial, settings)
    tracker = Tracker(limb, settings, initial)
    for line in _observability_warnings(tracker, initial):
        print(f"limbtrack: warning: {line}", file=sys.stderr)

    def draw(estimates: Path) -> None:
        from limbtrack.plot import plot_estimates

        prismatic = [j.name for j in limb.joints if j.kind == "prismatic"]
        plot_estimates(estimates, figure, prismatic=prismatic, title=out.name)  # type: ignore[arg-type]

    with writer.reading(inputs):
        report = track_to_files(
            tracker,
            recording,
            out,
            args.format,
            args.orientations,
            coordinate_map=cmap,
            plot=figure,
            on_estimates=draw if figure is not None else None,
            progress=args.progress,
            options=options,
            smooth=args.smooth,
        )
    print("\n".join(report.lines()))
    for line in report.warnings:
        print(f"limbtrack: warning: {line}", file=sys.stderr)
    if args.orientations:
        print(f"wrote segment orientations to {args.orientations}")
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from limbtrack.batch import BatchJob, check_jobs, track_many
    from limbtrack.limb import Limb
    from limbtrack.tracker import Tracker

    settings, options = _settings(args), _input_options(args)
    kwargs = _limb_arguments(args)
    limb = Limb(
        kwargs["urdf"],
        imus=kwargs["imus"],
        joints=kwargs["joints"],
        reference_pose=kwargs["reference_pose"],
        gravity=kwargs["gravity"],
    )  # validates once
    initial = _parse_initial(args.initial) if args.initial else None
    _check_initial(limb, initial, settings)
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
            options=options,
            smooth=args.smooth,
        )
        for r in args.recordings
    ]
    check_jobs(jobs)
    from limbtrack import writer
    from limbtrack.fit import fit_path

    outputs = [p for job in jobs for p in ((job.out, "output"), (fit_path(job.out), "fit summary"))]
    inputs = [(Path(r), "recording") for r in args.recordings if Path(r).exists()]
    writer.check_outputs(outputs, inputs + _inputs(URDF=args.urdf))
    results = track_many(
        jobs, scheduler=args.scheduler, n_workers=args.workers, progress=args.progress
    )
    failed = 0
    verdicts = {"ok": 0, "poor": 0, "does not fit": 0}
    for res in results:
        if res.ok:
            print(
                f"{res.job.recording}: {res.rows} rows -> {res.job.out} ({res.realtime_factor:.0f}x real time)"
            )
            if res.fit_verdict is not None:
                verdicts[res.fit_verdict] = verdicts.get(res.fit_verdict, 0) + 1
            if res.fit_brief is not None:
                print(
                    f"limbtrack: warning: {res.job.recording}: {res.fit_brief}; the angles and "
                    f"their std are not to be trusted (fit summary: {res.fit_json})",
                    file=sys.stderr,
                )
        else:
            failed += 1
            error = str(res.error)
            named = (
                error
                if error.startswith(str(res.job.recording))
                else f"{res.job.recording}: {error}"
            )
            print(f"limbtrack: error: {named}", file=sys.stderr)
    counts = ", ".join(f"{n} {verdict}" for verdict, n in verdicts.items())
    print(f"{len(results) - failed} of {len(results)} recordings tracked; fit: {counts}")
    return 1 if failed else 0


def _observability_warnings(tracker: Tracker, initial: dict[str, float] | None) -> list[str]:
    """Warnings on what the IMUs cannot see; a heading whose joints all start known is fine."""
    report = tracker.observability
    known = set(initial or {})
    out = []
    limb = tracker.user_limb
    heading_dims = sum(1 for d in report.absolute_unobservable if d.about_gravity)
    missing = [j.name for j in limb.joints if j.name not in known and not j.is_rotation]
    rotations = [j.name for j in limb.joints if j.is_rotation]
    if (missing or rotations) and tracker.gravity_rank + heading_dims < limb.nv:
        remedy = []
        if missing:
            remedy.append(
                "give the starting angle of every 1-DoF joint (--initial "
                + ",".join(f"{j}=RAD" for j in missing)
                + ")"
            )
        if rotations:
            remedy.append(
                f"let the chain move: the turns of {', '.join(rotations)} about gravity, which "
                "no still reading shows, follow from the gyros once it does (they start with "
                "a wide uncertainty)"
            )
        out.append(
            f"the starting pose is ambiguous: at rest the accelerometers fix only "
            f"{tracker.gravity_rank} of the {limb.nv} degrees of freedom, so several poses "
            "explain the first readings and start-up may pick a wrong one. Remedy: "
            + "; or ".join(remedy)
            + "."
        )
    for message in report.messages():
        heading = message.startswith("heading not observable")
        if heading and report.heading_joints and set(report.heading_joints) <= known:
            continue  # the starting pose fixes it; the gyros carry it from there
        out.append(message)
    return out


def _cmd_convert(args: argparse.Namespace) -> int:
    from limbtrack import writer
    from limbtrack.io import prepare_output
    from limbtrack.vendors import convert_to_csv

    prepare_output(args.out, args.sources)  # the exports are never overwritten
    names = [n.strip() for n in args.names.split(",")] if args.names else None
    with writer.reading(args.sources):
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

    model, _ = _load_full_model(path, "urdf")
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
    from limbtrack import writer
    from limbtrack.io import read_header, read_recording_csv, require_file
    from limbtrack.limb import Limb
    from limbtrack.opensim import read_estimates
    from limbtrack.view import Replay, default_imus, match_joints, quiet_server_messages, root_for

    estimates = Path(args.estimates)
    require_file(estimates, "estimates")
    inputs = [(estimates, "estimates"), *_inputs(recording=args.recording, URDF=args.urdf)]
    if args.save:
        writer.check_outputs([(Path(args.save), "--save")], inputs)
    columns, table = read_estimates(estimates)
    if not columns.joints:
        raise LimbtrackError(f"{args.estimates} has no joint columns (J with J_std)")
    base = args.base if args.base is not None else root_for(args.urdf, columns)
    left_out = match_joints(args.urdf, columns, base)
    imus = _parse_imus(args.imu) if args.imu else default_imus(args.urdf, columns.joints, base)
    gravity = _gravity(args.gravity)
    limb = Limb(args.urdf, imus=imus, joints=list(columns.joints), gravity=gravity, base=base)
    if left_out:
        print(
            f"note: the estimates have no joint(s) {', '.join(left_out)} of {args.urdf}: "
            "drawn at 0 (locked)"
        )
    recording = None
    if args.recording:
        names = [c[: -len("_gyr_x")] for c in read_header(args.recording) if c.endswith("_gyr_x")]
        recording = read_recording_csv(args.recording, names)
    quiet_server_messages()
    if args.save:
        with writer.reading(inputs):
            replay = Replay(limb, columns, table, args.urdf, recording, port=0)
            try:
                path = replay.save_html(args.save)
            finally:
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


def _cmd_plot(args: argparse.Namespace) -> int:
    from limbtrack import writer
    from limbtrack.io import require_file
    from limbtrack.plot import plot_estimates

    estimates = Path(args.estimates)
    require_file(estimates, "estimates")
    if args.truth:
        require_file(Path(args.truth), "truth")
    out = Path(args.out) if args.out else estimates.with_suffix(".png")
    inputs = [(estimates, "estimates"), *_inputs(truth=args.truth, URDF=args.urdf)]
    writer.check_outputs([(out, "figure")], inputs)
    joints = [j.strip() for j in args.joints.split(",") if j.strip()] if args.joints else None
    prismatic: list[str] = []
    if args.urdf:
        from limbtrack.limb import _load_full_model

        model, _ = _load_full_model(args.urdf, "urdf")
        prismatic = [
            model.names[j]
            for j in range(1, model.njoints)
            if model.joints[j].shortname().startswith("JointModelP")
        ]
    with writer.reading(inputs):
        path = plot_estimates(estimates, out, truth=args.truth, joints=joints, prismatic=prismatic)
    print(f"wrote {path}")
    return 0


def _cmd_osim(args: argparse.Namespace) -> int:
    from limbtrack import writer
    from limbtrack.io import require_file
    from limbtrack.limb import Limb
    from limbtrack.osim_model import write_osim

    out = Path(args.out)
    if args.motion:
        require_file(Path(args.motion), "motion")
    inputs = _inputs(URDF=args.urdf, motion=args.motion)
    writer.check_outputs([(out, "model")], inputs)
    limb = Limb(
        args.urdf,
        imus=_parse_imus(args.imu),
        joints=[j.strip() for j in args.joints.split(",") if j.strip()] if args.joints else None,
        reference_pose=_parse_assignments(args.reference, "--reference")
        if args.reference
        else None,
        gravity=_gravity(args.gravity),
        base=args.base,
    )
    with writer.reading(inputs):
        path = write_osim(out, limb, args.motion)
    from limbtrack.opensim import orientation_columns

    print(
        f"wrote {path}: {limb.robot_name}, coordinates as the .mot's columns, IMU frames "
        f"{', '.join(orientation_columns(limb))}"
        + (f"; default pose: the first row of {args.motion}" if args.motion else "")
    )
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


def _add_plan_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--urdf", required=True, metavar="LIMB.urdf", help="URDF file or model name")
    p.add_argument(
        "--candidate",
        action="append",
        default=[],
        metavar="NAME=FRAME",
        help="a candidate IMU site: NAME=FRAME or NAME=PARENT_LINK@x,y,z[,roll,pitch,yaw]; repeat",
    )
    p.add_argument(
        "--joints", metavar="J1,J2,...", help="joints (default: all between root and candidates)"
    )
    p.add_argument(
        "--reference", metavar="J=RAD,...", help="angles of untracked joints (default 0)"
    )
    p.add_argument(
        "--gravity", default="0,0,-9.81", metavar="GX,GY,GZ", help="[m/s^2] in the root frame"
    )
    _add_base_option(
        p, "ball or floating (a moving trunk: its heading about gravity stays unknown)"
    )
    p.add_argument(
        "--gyro-noise", type=_positive, metavar="RAD_S", help="gyro noise std (default 0.03)"
    )
    p.add_argument(
        "--accel-noise",
        type=_positive,
        metavar="M_S2",
        help="accelerometer noise std (default: as for track, 2.0 or 0.3 by the root and the "
        "full candidate set)",
    )
    p.add_argument(
        "--motion",
        metavar="ESTIMATES.csv",
        help="evaluate along recorded estimates (time + joint columns [rad])",
    )
    p.add_argument(
        "--truth",
        metavar="TRUTH.csv",
        help="true angles (same form): the bound along them, the filter's error in the figure",
    )
    p.add_argument(
        "--duration",
        type=_positive,
        default=20.0,
        metavar="S",
        help="synthetic motion length (default 20)",
    )
    p.add_argument(
        "--rate", type=_rate, default=100.0, metavar="HZ", help="sample rate (default 100)"
    )
    p.add_argument(
        "--ranges",
        metavar="J=LO:HI,...",
        help="synthetic motion range per joint [rad] (default: the joint limits)",
    )
    p.add_argument(
        "--bandwidth",
        type=_positive,
        metavar="HZ",
        help="highest frequency of the synthetic motion (default 0.8)",
    )
    p.add_argument(
        "--motions",
        type=_integer(1),
        default=4,
        metavar="M",
        help="synthetic motions averaged (default 4)",
    )
    p.add_argument(
        "--seed", type=_integer(0), default=0, help="seed of the synthetic motions (default 0)"
    )
    p.add_argument(
        "--budget", type=_integer(1), metavar="N", help="choose N sites among the candidates"
    )
    p.add_argument(
        "--weak-deg",
        type=_positive,
        default=2.0,
        metavar="DEG",
        help="a joint is weak above this bound (default 2)",
    )
    p.add_argument(
        "--known-start",
        action="store_true",
        help="the starting pose will be given (track --initial); default: start-up from the readings",
    )
    p.add_argument(
        "--no-gyro-bias", action="store_true", help="the tracker will not estimate gyro biases"
    )
    p.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the bound of a smoother, which sees the whole recording, as track's default "
        "output; --no-smooth: a filter's, each estimate from the samples up to it (track "
        "--no-smooth, a live stream)",
    )
    p.add_argument(
        "--figure",
        metavar="FILE.png",
        help="the bound per joint over time (and the filter's error with --truth)",
    )


def _parse_ranges(text: str) -> dict[str, tuple[float, float]]:
    """``J1=-0.5:1.2,J2=0:2`` -> {"J1": (-0.5, 1.2), "J2": (0.0, 2.0)} [rad]."""
    out: dict[str, tuple[float, float]] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, _, span = item.partition("=")
        lo, sep, hi = span.partition(":")
        try:
            values = (float(lo), float(hi))
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise UsageError(f"--ranges must look like JOINT=LO:HI,... [rad]; got {item!r}")
        out[name.strip()] = values
    return out


def _cmd_plan(args: argparse.Namespace) -> int:
    import time

    from limbtrack.limb import ImuSite, Limb
    from limbtrack.measurement import SensorNoise
    from limbtrack.plan import MotionSpec, filter_error, plan_placement, plot_plan
    from limbtrack.process import ProcessModel

    t0 = time.perf_counter()
    if not args.candidate:
        raise UsageError("no candidate IMU sites: give --candidate NAME=FRAME (repeatable)")
    candidates: dict = {}
    for spec in args.candidate:
        name, sep, where = spec.partition("=")
        if not sep or not name.strip() or not where.strip():
            raise UsageError(
                f"--candidate must be NAME=FRAME or NAME=PARENT@x,y,z[,r,p,y], got {spec!r}"
            )
        if name.strip() in candidates:
            raise UsageError(f"--candidate {name.strip()!r} given twice")
        candidates[name.strip()] = ImuSite.parse(where)
    if args.budget is not None and not 1 <= args.budget <= len(candidates):
        raise UsageError(
            f"--budget {args.budget} must be between 1 and the number of candidates "
            f"({len(candidates)}: {', '.join(candidates)})"
        )
    if args.motions < 1:
        raise UsageError(f"--motions must be at least 1, got {args.motions}")
    limb_args: dict = {
        "urdf": args.urdf,
        "joints": [j.strip() for j in args.joints.split(",") if j.strip()] if args.joints else None,
        "reference_pose": _parse_assignments(args.reference, "--reference")
        if args.reference
        else None,
        "gravity": _gravity(args.gravity),
        "base": args.base,
    }
    inputs = _inputs(URDF=args.urdf, motion=args.motion, truth=args.truth)
    if args.figure:
        from limbtrack import writer

        writer.check_outputs([(Path(args.figure), "--figure")], inputs)
    limb = Limb(imus=candidates, **limb_args)
    limb_args["joints"] = limb.joint_names
    defaults = SensorNoise()
    noise = SensorNoise(args.gyro_noise or defaults.gyro, args.accel_noise).for_limb(limb)
    spec = MotionSpec(
        motion=Path(args.motion) if args.motion else None,
        truth=Path(args.truth) if args.truth else None,
        duration=args.duration,
        rate_hz=args.rate,
        n_motions=args.motions,
        seed=args.seed,
        ranges=_parse_ranges(args.ranges) if args.ranges else None,
        bandwidth=args.bandwidth,
    )
    motions = spec.motions(limb)
    result = plan_placement(
        limb,
        motions,
        noise,
        ProcessModel(),
        budget=args.budget,
        weak_deg=args.weak_deg,
        known_start=args.known_start,
        gyro_bias=not args.no_gyro_bias,
        smoothed=args.smooth,
    )
    print(
        f"{limb.robot_name}: {len(limb.joints)} joints ({limb.nv} coordinates), "
        f"{len(candidates)} candidate sites; "
        f"gyro {noise.gyro:g} rad/s, accel {noise.accel:g} m/s^2; "
        f"{'known' if args.known_start else 'unknown'} start; "
        + (
            f"motion {args.truth or args.motion}"
            if (args.truth or args.motion)
            else f"{len(motions)} synthetic motions x {args.duration:g} s"
        )
    )
    print("\n".join(result.lines()))
    if args.figure:
        error = filter_error(
            result, limb_args, candidates, spec, noise, args.known_start, args.smooth
        )
        label = ("|smoothed error|" if args.smooth else "|filter error|") + (
            "" if args.motion else f" ({' + '.join(result.sets[0].imus)}, simulated readings)"
        )
        print(f"figure: {plot_plan(result, args.figure, error, error_label=label)}")
    print(f"wall time {time.perf_counter() - t0:.1f} s")
    return 0


COMMANDS = {
    "demo": _cmd_demo,
    "track": _cmd_track,
    "batch": _cmd_batch,
    "convert": _cmd_convert,
    "inspect": _cmd_inspect,
    "view": _cmd_view,
    "plot": _cmd_plot,
    "osim": _cmd_osim,
    "models": _cmd_models,
    "plan": _cmd_plan,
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
        with noting_interrupts(), quiet_libraries():
            return COMMANDS[args.command](args)
    except KeyboardInterrupt as e:
        return _interrupt(e)
    except BrokenPipeError as e:
        if e.filename is None:  # our stdout's reader left (``| head``): stop quietly, as
            return _reader_gone()  # cat and grep do; the output files are written first
        print(f"limbtrack: error: {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 1
    except Exception as e:
        # an interrupt inside a library (the CSV parser) may come back wrapped in its error
        if interrupted(e):
            return _interrupt(e)
        if isinstance(e, (LimbtrackError, ValueError)):  # ValueError: invalid settings
            print(error_text(str(e)), file=sys.stderr)
            _notes(e)
            return 1
        if isinstance(e, OSError):  # the environment: a full disk, an unwritable folder
            where = f"{e.filename}: " if e.filename else ""
            print(error_text(f"{where}{e.strerror or e}"), file=sys.stderr)
            _notes(e)
            return 1
        raise


#: Longest first line of a refusal [characters, a path counting as at most
#: :data:`PATH_WIDTH`]: what is wrong; details follow on the lines below it.
FIRST_LINE = 200
PATH_WIDTH = 12
_CONTINUATION = "limbtrack:   "


def error_text(message: str, width: int = FIRST_LINE) -> str:
    """``limbtrack: error: MESSAGE``, its first line at most ``width`` characters where the
    message allows (file paths counted as :data:`PATH_WIDTH`: they are the user's own): a
    longer one is broken after a clause (``: ``, ``; `` or ``, but `` outside parentheses),
    the rest on indented lines of about the same width."""
    lines = []
    text = f"limbtrack: error: {message.strip()}"
    while _width(text) > width:
        cut = _clause_end(text, width)
        if cut is None:
            break
        lines.append(text[:cut].rstrip())
        text = _CONTINUATION + text[cut:].lstrip()
    lines.append(text)
    return "\n".join(lines)


def _widths(text: str) -> list[int]:
    """How much each character of ``text`` counts toward a line's width: a file path (a
    word with a slash) at most :data:`PATH_WIDTH` in all."""
    out = [1] * len(text)
    start = 0
    for word in text.split(" "):
        if ("/" in word or "\\" in word) and len(word) > PATH_WIDTH:
            for i in range(start + PATH_WIDTH, start + len(word)):
                out[i] = 0
        start += len(word) + 1
    return out


def _width(text: str) -> int:
    return sum(_widths(text))


def _clause_end(text: str, width: int) -> int | None:
    """The end of the last clause of ``text`` within ``width`` (after its separator),
    outside parentheses and quotes; None if there is none past the prefix."""
    depth, quote, best, used = 0, "", None, 0
    for i, (c, w) in enumerate(zip(text, _widths(text))):
        used += w
        if used > width:
            break
        if quote:
            quote = "" if c == quote else quote
        elif c in "'\"" and (i == 0 or not text[i - 1].isalnum()):
            quote = c
        elif c in "([{":
            depth += 1
        elif c in ")]}":
            depth = max(0, depth - 1)
        elif depth == 0 and i > len(_CONTINUATION) + 10:
            if text.startswith((": ", "; "), i) or text.startswith(", but ", i):
                best = i + 1
    return best


def _notes(e: BaseException) -> None:
    """What the library added to an error on its way out (PEP 678 notes: the partial fit
    summary of a run that stopped early), one line each."""
    for note in getattr(e, "__notes__", ()):
        print(f"limbtrack: {note}", file=sys.stderr)


#: Exit status when the reader of stdout went away: 128 + SIGPIPE, what a shell reports for
#: a command that a broken pipe stopped.
BROKEN_PIPE_STATUS = 141


def _reader_gone() -> int:
    """Stdout's reader closed the pipe: point stdout at the null device (so that the
    interpreter's last flush does not complain) and exit with :data:`BROKEN_PIPE_STATUS`."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no real stdout (embedded): nothing to flush to
        pass
    return BROKEN_PIPE_STATUS


def _interrupt(e: BaseException) -> int:
    print("limbtrack: interrupted; rows written so far are kept", file=sys.stderr)
    _notes(e)
    return 130


if __name__ == "__main__":
    sys.exit(main())
