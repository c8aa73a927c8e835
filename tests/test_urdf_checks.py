"""Every URDF defect named, joint or link, before Pinocchio's parser sees the model: each by
its message through the API, and through every command that reads a URDF (track, inspect,
plan, view, osim) as one line and exit status 1 — never a segmentation fault."""

from __future__ import annotations

import pytest
from conftest import run_cli as run

from limbtrack.catalog import available_models, find_urdf
from limbtrack.errors import URDFDefect, URDFError
from limbtrack.limb import Limb
from limbtrack.urdf_checks import check_urdf


def joint(name: str, parent: str, child: str, kind: str = "revolute", extra: str = "") -> str:
    limit = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if kind == "revolute" else ""
    body = extra or '<axis xyz="0 0 1"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f"{body}{limit}</joint>"
    )


def robot(*parts: str, links: str = "abc") -> str:
    return (
        "<robot name='r'>"
        + "".join(f"<link name='{k}'/>" for k in links)
        + "".join(parts)
        + "</robot>"
    )


#: defect -> (URDF text, the message, by regular expression)
DEFECTS = {
    "loop": (
        robot(joint("j1", "a", "b"), joint("j2", "b", "c"), joint("j3", "c", "b")),
        r"link 'b' is the child of two joints, 'j1' and 'j3'",
    ),
    "closed loop without a root": (
        robot(joint("j1", "a", "b"), joint("j2", "b", "a"), links="ab"),
        r"the tree has a loop through joints 'j2', 'j1'",
    ),
    "joint onto itself": (
        robot(joint("j1", "a", "b"), joint("j2", "b", "b"), links="ab"),
        r"joint 'j2' joins link 'b' to itself",
    ),
    "duplicate joint": (
        robot(joint("j", "a", "b"), joint("j", "b", "c")),
        r"joint 'j' is defined twice",
    ),
    "duplicate link": (
        robot(joint("j", "a", "b"), links="abb"),
        r"link 'b' is defined twice",
    ),
    "two roots": (
        robot(joint("j", "a", "b"), joint("k", "c", "d"), links="abcd"),
        r"the tree has 2 root links \(a, c\)",
    ),
    "unknown joint type": (
        robot(joint("j", "a", "b", kind="hinge"), links="ab"),
        r"joint 'j' has type 'hinge'; URDF joint types: revolute, continuous, prismatic",
    ),
    "nan axis": (
        robot(joint("j", "a", "b", extra="<axis xyz='0 nan 1'/>"), links="ab"),
        r"""joint 'j' axis xyz="0 nan 1" must be 3 finite numbers""",
    ),
    "zero axis": (
        robot(joint("j", "a", "b", extra="<axis xyz='0 0 0'/>"), links="ab"),
        r"""joint 'j' axis xyz="0 0 0" has no direction""",
    ),
    "infinite origin": (
        robot(joint("j", "a", "b", extra="<origin xyz='0 inf 0'/><axis xyz='0 0 1'/>"), links="ab"),
        r"""joint 'j' origin xyz="0 inf 0" must be 3 finite numbers""",
    ),
    "nan inertial origin": (
        "<robot name='r'><link name='a'/><link name='b'><inertial><origin rpy='nan 0 0'/>"
        "<mass value='1'/></inertial></link>" + joint("j", "a", "b") + "</robot>",
        r"""link 'b' origin rpy="nan 0 0" must be 3 finite numbers""",
    ),
    "missing link": (
        robot(joint("j", "a", "zz"), links="ab"),
        r"joint 'j' has child link 'zz', which is not a link of the URDF",
    ),
    "negative mass": (
        "<robot name='r'><link name='a'/><link name='b'><inertial><mass value='-1'/>"
        "</inertial></link>" + joint("j", "a", "b") + "</robot>",
        r"""link 'b' mass value="-1" must be a number >= 0""",
    ),
    "limits upside down": (
        robot(
            "<joint name='j' type='revolute'><parent link='a'/><child link='b'/><axis xyz='0 0 1'/>"
            "<limit lower='1' upper='-1' effort='1' velocity='1'/></joint>",
            links="ab",
        ),
        r"joint 'j' limit lower 1 is above upper -1",
    ),
}


@pytest.mark.parametrize("defect", list(DEFECTS))
def test_each_defect_is_named(defect):
    text, message = DEFECTS[defect]
    with pytest.raises(URDFDefect, match=r"^the URDF text: " + message):
        check_urdf(text, "the URDF text")
    with pytest.raises(URDFDefect, match=message):  # the limb checks before Pinocchio
        Limb(text, imus={"w": "b"})


def test_every_catalog_model_passes():
    for name in available_models():
        check_urdf(find_urdf(name).read_text(), name)


def test_what_is_not_a_urdf():
    with pytest.raises(URDFError, match=r"could not be parsed as XML"):
        check_urdf("<robot name='r'><link name='a'></robot>")
    with pytest.raises(URDFError, match=r"its root element is <robots>, not <robot>"):
        check_urdf("<robots><robot/></robots>")


# ---------------------------------------------------------------------- every command
@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("urdf_checks")
    (folder / "loop.urdf").write_text(DEFECTS["loop"][0])
    (folder / "zero_axis.urdf").write_text(DEFECTS["zero axis"][0])
    (folder / "rec.csv").write_text(
        "time,w_gyr_x,w_gyr_y,w_gyr_z,w_acc_x,w_acc_y,w_acc_z\n0,0,0,0,0,0,9.81\n0.01,0,0,0,0,0,9.81\n"
    )
    (folder / "est.csv").write_text("time,j1,j1_std,flags\n0,0,0.01,0\n")
    return folder


COMMANDS = {
    "track": ["track", "rec.csv", "--urdf", "{urdf}", "--imu", "w=b", "--out", "e.csv"],
    "inspect": ["inspect", "{urdf}"],
    "plan": ["plan", "--urdf", "{urdf}", "--candidate", "w=b"],
    "view": ["view", "est.csv", "--urdf", "{urdf}", "--imu", "w=b", "--save", "r.html"],
    "osim": ["osim", "--urdf", "{urdf}", "--imu", "w=b", "--out", "m.osim"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize(("urdf", "message"), [
    ("loop.urdf", "loop.urdf: link 'b' is the child of two joints, 'j1' and 'j3'"),
    ("zero_axis.urdf", """zero_axis.urdf: joint 'j' axis xyz="0 0 0" has no direction"""),
])  # fmt: skip
def test_every_command_names_the_defect(files, command, urdf, message):
    if command == "view":
        pytest.importorskip("viser", reason='pip install "limbtrack[view]"')
    res = run(*(a.format(urdf=urdf) for a in COMMANDS[command]), cwd=files)
    assert res.returncode == 1, (res.returncode, res.stderr)  # not 139: no segfault
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"limbtrack: error: {message}"), res.stderr
    assert not {"e.csv", "r.html", "m.osim"} & {p.name for p in files.iterdir()}
