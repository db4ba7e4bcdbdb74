"""Tests of the BVH reader, the limb angles of CMU-style skeletons and BVH datasets, on
files written here."""

import numpy as np
import pytest

from gesture_prims import bvh_dataset
from gesture_prims._errors import InputError
from gesture_prims.io import (
    bvh_arm_angles,
    bvh_arm_joints,
    bvh_limb_angles,
    bvh_limb_joints,
    load_bvh,
)
from gesture_prims.kinematics import LIMBS

# A CMU-style skeleton (names as in the CMU BVH conversions): Y up, facing +Z, T-pose,
# so the subject's right is -X and the right arm's bones point along -X.
# (name, parent, offset, channel order); the root also has Xposition Yposition Zposition.
SKELETON = [
    ("Hips", None, (0.0, 0.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("LowerBack", "Hips", (0.0, 2.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("Spine", "LowerBack", (0.0, 2.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("Spine1", "Spine", (0.0, 2.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("Neck", "Spine1", (0.0, 2.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("Head", "Neck", (0.0, 1.5, 0.0), "Zrotation Yrotation Xrotation"),
    ("LeftShoulder", "Spine1", (0.0, 2.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("LeftArm", "LeftShoulder", (3.5, 0.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("LeftForeArm", "LeftArm", (6.0, 0.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("LeftHand", "LeftForeArm", (5.0, 0.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("RightShoulder", "Spine1", (0.0, 2.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("RightArm", "RightShoulder", (-3.5, 0.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("RightForeArm", "RightArm", (-6.0, 0.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("RightHand", "RightForeArm", (-5.0, 0.0, 0.0), "Xrotation Yrotation Zrotation"),
    ("RightUpLeg", "Hips", (-1.5, -1.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("RightLeg", "RightUpLeg", (0.0, -8.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("RightFoot", "RightLeg", (0.0, -8.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("LeftUpLeg", "Hips", (1.5, -1.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("LeftLeg", "LeftUpLeg", (0.0, -8.0, 0.0), "Zrotation Yrotation Xrotation"),
    ("LeftFoot", "LeftLeg", (0.0, -8.0, 0.0), "Zrotation Yrotation Xrotation"),
]
END_SITES = {
    "Head": (0.0, 1.0, 0.0),
    "LeftHand": (1.5, 0.0, 0.0),
    "RightHand": (-1.5, 0.0, 0.0),
    "RightFoot": (0.0, -1.0, 2.0),
    "LeftFoot": (0.0, -1.0, 2.0),
}


def _hierarchy(skeleton=SKELETON, rename=lambda n: n, end_sites=END_SITES):
    children = {}
    for name, parent, _, _ in skeleton:
        children.setdefault(parent, []).append(name)
    info = {name: (offset, ch) for name, _, offset, ch in skeleton}
    lines = ["HIERARCHY"]

    def joint(name, depth, root=False):
        pad = "  " * depth
        offset, ch = info[name]
        lines.append(f"{pad}{'ROOT' if root else 'JOINT'} {rename(name)}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}")
        if root:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {ch}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {ch}")
        for child in children.get(name, []):
            joint(child, depth + 1)
        if name in end_sites:
            e = end_sites[name]
            lines.extend(
                [
                    f"{pad}  End Site",
                    f"{pad}  {{",
                    f"{pad}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}",
                    f"{pad}  }}",
                ]
            )
        lines.append(f"{pad}}}")

    joint(skeleton[0][0], 0, root=True)
    return lines


def write_bvh(
    path, frames, frame_time=1 / 120, rename=lambda n: n, skeleton=SKELETON, end_sites=END_SITES
):
    """`frames`: a list of dicts joint -> {"Xrotation": deg, ...} (and "pos" for the root)."""
    lines = _hierarchy(skeleton, rename, end_sites)
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time:.6f}"]
    for f in frames:
        values = list(f.get("pos", (0.0, 0.0, 0.0)))
        for name, _, _, ch in skeleton:
            values += [f.get(name, {}).get(c, 0.0) for c in ch.split()]
        lines.append(" ".join(f"{v:.6f}" for v in values))
    path.write_text("\n".join(lines) + "\n")
    return path


def _axis_matrix(axis, deg):
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def reference_positions(frame):
    """World positions by homogeneous 4x4 transforms, one joint at a time:
    M = M_parent @ Translate(offset [+ root position]) @ Rotate(channels in order)."""
    world = {}
    out = {}
    for name, parent, offset, ch in SKELETON:
        m = np.eye(4)
        m[:3, 3] = np.asarray(offset) + (
            np.asarray(frame.get("pos", (0, 0, 0))) if parent is None else 0.0
        )
        r = np.eye(4)
        for c in ch.split():
            r[:3, :3] = r[:3, :3] @ _axis_matrix(c[0], frame.get(name, {}).get(c, 0.0))
        world[name] = (np.eye(4) if parent is None else world[parent]) @ m @ r
        out[name] = world[name][:3, 3]
        if name in END_SITES:
            out[f"{name}_End"] = (world[name] @ np.r_[END_SITES[name], 1.0])[:3]
    return out


def _random_frame(rng):
    f = {"pos": tuple(rng.uniform(-20, 20, 3))}
    for name, _, _, ch in SKELETON:
        f[name] = {c: float(rng.uniform(-170, 170)) for c in ch.split()}
    return f


def test_forward_kinematics_matches_a_hand_written_one(tmp_path):
    rng = np.random.default_rng(0)
    frames = [_random_frame(rng) for _ in range(6)]
    bvh = load_bvh(write_bvh(tmp_path / "walk.bvh", frames, frame_time=0.01))
    names = [n for n, *_ in SKELETON]
    assert list(bvh.names) == sorted(
        names + [f"{n}_End" for n in END_SITES], key=lambda n: _order(n, names)
    )
    assert bvh.positions.shape == (6, len(names) + len(END_SITES), 3)
    assert bvh.frame_time == pytest.approx(0.01)
    np.testing.assert_allclose(bvh.times, 0.01 * np.arange(6))
    assert bvh.parents[0] == -1 and bvh.names[bvh.parents[bvh.index("RightForeArm")]] == "RightArm"
    for t, f in enumerate(frames):
        ref = reference_positions(f)
        for name, p in ref.items():
            np.testing.assert_allclose(bvh.positions[t, bvh.index(name)], p, atol=1e-4)
    rot = bvh.rotations
    np.testing.assert_allclose(
        np.swapaxes(rot, -1, -2) @ rot, np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )


def _order(name, names):
    """Hierarchy order of `names`: depth first, children in file order, each End Site
    right after its joint's subtree."""
    children = {}
    for joint, parent, _, _ in SKELETON:
        children.setdefault(parent, []).append(joint)
    order = []

    def walk(joint):
        order.append(joint)
        for child in children.get(joint, []):
            walk(child)
        if joint in END_SITES:
            order.append(f"{joint}_End")

    walk(SKELETON[0][0])
    return order.index(name)


# Known poses of the right arm (the T-pose has it along -X, the subject's right):
#   Zrotation +90 on RightArm turns -X into -Y: hanging.
#   Yrotation +90 on RightArm turns -X into +Z: forward.
#   Zrotation -90 turns -X into +Y: overhead.
#   On RightForeArm, Zrotation -90 (with the upper arm forward) bends the forearm up.
POSES = [
    ({"RightArm": {"Zrotation": 90.0}}, {"elevation": -90.0, "flexion": 0.0}),
    ({"RightArm": {"Yrotation": 90.0}}, {"elevation": 0.0, "azimuth": 0.0, "flexion": 0.0}),
    ({}, {"elevation": 0.0, "azimuth": 90.0, "flexion": 0.0}),
    ({"RightArm": {"Zrotation": -90.0}}, {"elevation": 90.0, "azimuth": 0.0}),
    (
        {"RightArm": {"Yrotation": 90.0}, "RightForeArm": {"Zrotation": -90.0}},
        {"elevation": 0.0, "azimuth": 0.0, "flexion": 90.0, "twist": 0.0},
    ),
    (
        {"RightArm": {"Zrotation": 90.0}, "RightForeArm": {"Yrotation": -45.0}},
        {"elevation": -90.0, "flexion": 45.0},
    ),
]
INDEX = {"elevation": 0, "azimuth": 1, "twist": 2, "flexion": 3}


@pytest.mark.parametrize("twist", ["positions", "rotations"])
@pytest.mark.parametrize("turn", [0.0, 73.0])
def test_arm_angles_of_known_poses(tmp_path, turn, twist):
    """The body turned about the vertical and moved does not change the angles. The twist
    is checked from positions only: these poses bend the elbow about two different axes,
    so no rotation twist (a hinge's) can match the forearm's on both."""
    frames = [dict(pose, Hips={"Yrotation": turn}, pos=(5.0, 30.0, -7.0)) for pose, _ in POSES]
    bvh = load_bvh(write_bvh(tmp_path / "poses.bvh", frames))
    angles = bvh_arm_angles(bvh, twist=twist)
    assert angles.shape == (len(POSES), 4)
    for t, (_, want) in enumerate(POSES):
        for key, value in want.items():
            if key == "twist" and twist == "rotations":
                continue
            got = angles[t, INDEX[key]]
            if key == "twist":  # unwrapped over the frames, which jump from pose to pose
                got = (got - value + 180.0) % 360.0 - 180.0 + value
            assert got == pytest.approx(value, abs=1e-6), (t, key)


def test_left_arm_is_mirrored(tmp_path):
    # the left arm's T-pose points along +X (the subject's left)
    frames = [{"LeftArm": {"Zrotation": -90.0}}, {"LeftArm": {"Yrotation": -90.0}}, {}]
    angles = bvh_arm_angles(load_bvh(write_bvh(tmp_path / "left.bvh", frames)), side="left")
    np.testing.assert_allclose(angles[0, 0], -90.0, atol=1e-6)  # hanging
    np.testing.assert_allclose(angles[1, :2], [0.0, 0.0], atol=1e-6)  # forward
    np.testing.assert_allclose(angles[2, :2], [0.0, 90.0], atol=1e-6)  # out to the side


def test_name_variants_and_explicit_joints(tmp_path):
    frames = [{"RightArm": {"Yrotation": 90.0}, "RightForeArm": {"Zrotation": -90.0}}]
    plain = bvh_arm_angles(load_bvh(write_bvh(tmp_path / "a.bvh", frames)))
    mixamo = load_bvh(write_bvh(tmp_path / "b.bvh", frames, rename=lambda n: f"mixamorig:{n}"))
    np.testing.assert_allclose(bvh_arm_angles(mixamo), plain, atol=1e-9)
    joints = bvh_arm_joints(mixamo)
    assert mixamo.names[joints["shoulder"]] == "mixamorig:RightArm"
    assert mixamo.names[joints["neck"]] == "mixamorig:Neck"
    # naming the joints: the torso from Spine1 instead of Spine gives the same frame here
    explicit = bvh_arm_angles(mixamo, joints={"spine": "mixamorig:Spine1"})
    np.testing.assert_allclose(explicit, plain, atol=1e-9)
    with pytest.raises(InputError, match="unknown role"):
        bvh_arm_angles(mixamo, joints={"hip": "mixamorig:Hips"})
    with pytest.raises(InputError, match="no joint named"):
        bvh_arm_angles(mixamo, joints={"wrist": "RightHand"})


def test_missing_arm_joint_is_named(tmp_path):
    frames = [{}]
    bvh = load_bvh(
        write_bvh(
            tmp_path / "odd.bvh", frames, rename=lambda n: n.replace("RightForeArm", "R_Bone7")
        )
    )
    with pytest.raises(InputError, match="right elbow"):
        bvh_arm_angles(bvh)
    with pytest.raises(InputError, match="side"):
        bvh_arm_angles(bvh, side="both")


def _bvh_text(tmp_path):
    return (write_bvh(tmp_path / "ok.bvh", [{}, {}])).read_text()


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda s: s.replace("MOTION", "MOTIONS"), "no MOTION"),
        (lambda s: s.replace("Frames: 2", "Frames: 3"), "Frames: 3 but 2"),
        (lambda s: s.replace("Frame Time", "FrameTime"), "Frame Time"),
        (lambda s: s.replace("Xrotation", "Wrotation", 1), "unknown channel 'Wrotation'"),
        (lambda s: s.replace("OFFSET 0.000000 2.000000", "OFFSET zero 2.000000", 1), "'zero'"),
        (lambda s: s.replace("HIERARCHY", "HIERARCH"), "HIERARCHY"),
        (lambda s: s.rsplit("\n", 2)[0] + "\n" + s.rsplit("\n", 2)[1][:-9] + "\n", "values"),
        (
            lambda s: (
                s.rsplit("\n", 2)[0]
                + "\n"
                + s.rsplit("\n", 2)[1].replace("0.000000", "x", 1)
                + "\n"
            ),
            "'x' is not a number",
        ),
        (
            lambda s: (
                s.rsplit("\n", 2)[0]
                + "\n"
                + s.rsplit("\n", 2)[1].replace("0.000000", "nan", 1)
                + "\n"
            ),
            "NaN",
        ),
        (lambda s: s.replace("}\nMOTION", "\nMOTION", 1), "ends early"),
    ],
)
def test_bad_files_name_the_file(tmp_path, edit, match):
    path = tmp_path / "bad.bvh"
    path.write_text(edit(_bvh_text(tmp_path)))
    with pytest.raises(InputError, match=match) as err:
        load_bvh(path)
    assert str(path) in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_bvh(tmp_path / "none.bvh")


def _wrap(x, centre=0.0):
    """`x` on the branch nearest `centre`, degrees."""
    return (np.asarray(x) - centre + 180.0) % 360.0 - 180.0 + centre


# Known poses of the right leg (standing: the thigh and shin along -Y; the subject faces +Z):
#   RightLeg Xrotation +90 turns the shin to -Z: the knee bent 90 degrees, the foot behind;
#   RightUpLeg Xrotation -90 turns the thigh to +Z: raised forward;
#   RightUpLeg Zrotation -45 swings it out to the subject's right (-X).
LEG_POSES = [
    ({}, {"elevation": -90.0, "flexion": 0.0}),
    ({"RightLeg": {"Xrotation": 90.0}}, {"elevation": -90.0, "flexion": 90.0, "twist": 180.0}),
    ({"RightUpLeg": {"Xrotation": -90.0}}, {"elevation": 0.0, "azimuth": 0.0, "flexion": 0.0}),
    (
        {"RightUpLeg": {"Xrotation": -90.0}, "RightLeg": {"Xrotation": 90.0}},
        {"elevation": 0.0, "azimuth": 0.0, "flexion": 90.0, "twist": 180.0},
    ),
    (
        {"RightUpLeg": {"Zrotation": -45.0}},
        {"elevation": -90 * np.cos(np.pi / 4), "azimuth": 90 * np.sin(np.pi / 4), "flexion": 0.0},
    ),
    ({"RightLeg": {"Xrotation": 45.0}}, {"elevation": -90.0, "flexion": 45.0}),
]


@pytest.mark.parametrize("twist", ["positions", "rotations"])
@pytest.mark.parametrize("turn", [0.0, -121.0])
def test_leg_angles_of_known_poses(tmp_path, turn, twist):
    """Standing is elevation -90 and flexion 0, the thigh raised forward elevation 0, a knee
    bent 90 flexion 90 with the shin behind (twist 180, the arm's convention: 0 would bend it
    forward); the knee is a hinge here, so both twist sources agree."""
    frames = [dict(pose, Hips={"Yrotation": turn}, pos=(1.0, 17.0, 4.0)) for pose, _ in LEG_POSES]
    bvh = load_bvh(write_bvh(tmp_path / "legs.bvh", frames))
    angles = bvh_limb_angles(bvh, ("right_leg",), twist=twist)
    assert angles.shape == (len(LEG_POSES), 4)
    for t, (_, want) in enumerate(LEG_POSES):
        for key, value in want.items():
            got = angles[t, INDEX[key]]
            if key == "twist":
                got = _wrap(got, value)
            assert got == pytest.approx(value, abs=1e-6), (t, key)
    idx = bvh_limb_joints(bvh, ("right_leg",))
    assert [bvh.names[idx[f"right_leg.{r}"]] for r in ("hip", "knee", "ankle")] == [
        "RightUpLeg",
        "RightLeg",
        "RightFoot",
    ]


def _mirror(pose):
    """The mirror image (through the body's sagittal plane, X = 0) of a right-limb pose, on
    the left limb: Z and Y rotations change sign, X rotations stay."""
    sign = {"Xrotation": 1.0, "Yrotation": -1.0, "Zrotation": -1.0}
    return {
        name.replace("Right", "Left"): {c: sign[c] * v for c, v in ch.items()}
        for name, ch in pose.items()
    }


MIXED_LEG = [
    {
        "RightUpLeg": {"Zrotation": -30.0, "Xrotation": -50.0, "Yrotation": 25.0},
        "RightLeg": {"Xrotation": 70.0},
    },
    {"RightUpLeg": {"Yrotation": -40.0, "Xrotation": 20.0}, "RightLeg": {"Xrotation": 30.0}},
]


@pytest.mark.parametrize("twist", ["positions", "rotations"])
def test_left_leg_is_mirrored(tmp_path, twist):
    """The mirror image of a right-leg motion on the left leg gives the same four angles,
    the twist included; the same motion on the left leg does not."""
    right = [pose for pose, _ in LEG_POSES] + MIXED_LEG
    r = bvh_limb_angles(load_bvh(write_bvh(tmp_path / "r.bvh", right)), "right_leg", twist=twist)
    mirrored = load_bvh(write_bvh(tmp_path / "l.bvh", [_mirror(p) for p in right]))
    left = bvh_limb_angles(mirrored, "left_leg", twist=twist)
    left[:, 2] = _wrap(left[:, 2], r[:, 2])
    np.testing.assert_allclose(left, r, atol=1e-6)
    same = load_bvh(
        write_bvh(
            tmp_path / "s.bvh",
            [{k.replace("Right", "Left"): v for k, v in p.items()} for p in right],
        )
    )
    assert np.abs(bvh_limb_angles(same, "left_leg")[:, 1] - r[:, 1]).max() > 20


def _random_limb_frames(rng, n):
    frames = []
    for _ in range(n):
        f = {"Hips": {"Yrotation": float(rng.uniform(-180, 180))}}
        for name in ("RightArm", "LeftArm", "RightUpLeg", "LeftUpLeg"):
            f[name] = {c: float(rng.uniform(-50, 50)) for c in ("Xrotation", "Yrotation")}
        f["RightArm"]["Zrotation"], f["LeftArm"]["Zrotation"] = 80.0, -80.0
        for name in ("RightForeArm", "LeftForeArm"):
            f[name] = {"Yrotation": float(rng.uniform(10, 100)) * (1 if "Right" in name else -1)}
        for name in ("RightLeg", "LeftLeg"):
            f[name] = {"Xrotation": float(rng.uniform(10, 100))}
        frames.append(f)
    return frames


@pytest.mark.parametrize("twist", ["positions", "rotations"])
def test_every_limb_is_sixteen_angles_in_the_order_given(tmp_path, twist):
    bvh = load_bvh(
        write_bvh(tmp_path / "all.bvh", _random_limb_frames(np.random.default_rng(1), 12))
    )
    every = bvh_limb_angles(bvh, LIMBS, twist=twist)
    assert every.shape == (12, 16)
    for i, limb in enumerate(LIMBS):
        np.testing.assert_allclose(
            every[:, 4 * i : 4 * i + 4], bvh_limb_angles(bvh, limb, twist=twist), atol=1e-9
        )
    backwards = bvh_limb_angles(bvh, LIMBS[::-1], twist=twist)
    np.testing.assert_allclose(
        backwards, every.reshape(12, 4, 4)[:, ::-1].reshape(12, 16), atol=1e-9
    )
    np.testing.assert_allclose(every[:, :4], bvh_arm_angles(bvh, twist=twist), atol=1e-9)
    np.testing.assert_allclose(every[:, 4:8], bvh_arm_angles(bvh, "left", twist=twist), atol=1e-9)
    # the legs are bent 10 to 100 degrees at the knee and swing about the hip
    assert 10 - 1e-6 <= every[:, 11].min() and every[:, 11].max() <= 100 + 1e-6
    with pytest.raises(InputError, match="unknown limb"):
        bvh_limb_angles(bvh, ("right_arm", "tail"))
    with pytest.raises(InputError, match="twist"):
        bvh_limb_angles(bvh, twist="sensors")


# The same skeleton under other naming schemes: CMU's 3dsMax-friendly release (where
# "RightShoulder" is the upper arm, not the clavicle), the ASF names of direct AMC
# conversions, Reallusion Character Creator, and Mixamo's namespace.
SCHEMES = {
    "cmu-3dsmax": {
        "LowerBack": "lowerback",
        "Spine": "Chest",
        "Spine1": "Chest2",
        "RightShoulder": "RightCollar",
        "RightArm": "RightShoulder",
        "RightForeArm": "RightElbow",
        "RightHand": "RightWrist",
        "LeftShoulder": "LeftCollar",
        "LeftArm": "LeftShoulder",
        "LeftForeArm": "LeftElbow",
        "LeftHand": "LeftWrist",
        "RightUpLeg": "RightHip",
        "RightLeg": "RightKnee",
        "RightFoot": "RightAnkle",
        "LeftUpLeg": "LeftHip",
        "LeftLeg": "LeftKnee",
        "LeftFoot": "LeftAnkle",
    },
    "asf": {
        "Hips": "root",
        "LowerBack": "lowerback",
        "Spine": "upperback",
        "Spine1": "thorax",
        "Neck": "lowerneck",
        "Head": "head",
        "RightShoulder": "rclavicle",
        "RightArm": "rhumerus",
        "RightForeArm": "rradius",
        "RightHand": "rwrist",
        "LeftShoulder": "lclavicle",
        "LeftArm": "lhumerus",
        "LeftForeArm": "lradius",
        "LeftHand": "lwrist",
        "RightUpLeg": "rfemur",
        "RightLeg": "rtibia",
        "RightFoot": "rfoot",
        "LeftUpLeg": "lfemur",
        "LeftLeg": "ltibia",
        "LeftFoot": "lfoot",
    },
    "character-creator": {
        "Hips": "CC_Base_Hip",
        "LowerBack": "CC_Base_Waist",
        "Spine": "CC_Base_Spine01",
        "Spine1": "CC_Base_Spine02",
        "Neck": "CC_Base_NeckTwist01",
        "Head": "CC_Base_Head",
        "RightShoulder": "CC_Base_R_Clavicle",
        "RightArm": "CC_Base_R_Upperarm",
        "RightForeArm": "CC_Base_R_Forearm",
        "RightHand": "CC_Base_R_Hand",
        "LeftShoulder": "CC_Base_L_Clavicle",
        "LeftArm": "CC_Base_L_Upperarm",
        "LeftForeArm": "CC_Base_L_Forearm",
        "LeftHand": "CC_Base_L_Hand",
        "RightUpLeg": "CC_Base_R_Thigh",
        "RightLeg": "CC_Base_R_Calf",
        "RightFoot": "CC_Base_R_Foot",
        "LeftUpLeg": "CC_Base_L_Thigh",
        "LeftLeg": "CC_Base_L_Calf",
        "LeftFoot": "CC_Base_L_Foot",
    },
    "mixamo": None,
}


@pytest.mark.parametrize("scheme", sorted(SCHEMES))
def test_naming_schemes_give_the_same_angles(tmp_path, scheme):
    """Limbs moving, the spine straight (so every scheme's spine and neck joints span the
    same torso axis): every limb's angles as with the CMU MotionBuilder names."""
    frames = _random_limb_frames(np.random.default_rng(2), 8)
    plain = load_bvh(write_bvh(tmp_path / "plain.bvh", frames))
    names = SCHEMES[scheme]
    rename = (lambda n: f"mixamorig:{n}") if names is None else (lambda n: names.get(n, n))
    other = load_bvh(write_bvh(tmp_path / f"{scheme}.bvh", frames, rename=rename))
    np.testing.assert_allclose(
        bvh_limb_angles(other, LIMBS), bvh_limb_angles(plain, LIMBS), atol=1e-9
    )
    idx = bvh_limb_joints(other, LIMBS)
    for role, joint in [
        ("right_arm.shoulder", "RightArm"),
        ("left_leg.hip", "LeftUpLeg"),
        ("left_leg.ankle", "LeftFoot"),
        ("right_arm.wrist", "RightHand"),
    ]:
        assert other.names[idx[role]] == rename(joint), role


def test_explicit_limb_joints(tmp_path):
    frames = _random_limb_frames(np.random.default_rng(3), 5)
    path = write_bvh(
        tmp_path / "odd.bvh",
        frames,
        rename=lambda n: {"LeftLeg": "Bone_17", "LeftFoot": "Bone_18"}.get(n, n),
    )
    bvh = load_bvh(path)
    with pytest.raises(InputError, match=r"left knee \(left_leg.knee\)"):
        bvh_limb_angles(bvh, ("left_leg",))
    # the right leg does not need the left one
    assert bvh_limb_angles(bvh, ("right_leg",)).shape == (5, 4)
    named = bvh_limb_angles(bvh, ("left_leg",), joints={"left_leg.knee": "Bone_17"})
    plain = load_bvh(write_bvh(tmp_path / "plain.bvh", frames))
    np.testing.assert_allclose(named, bvh_limb_angles(plain, ("left_leg",)), atol=1e-9)
    # the ankle is the knee's only child, found without its name
    idx = bvh_limb_joints(bvh, ("left_leg",), {"left_leg.knee": "Bone_17"})
    assert bvh.names[idx["left_leg.ankle"]] == "Bone_18"
    with pytest.raises(InputError, match="unknown role"):
        bvh_limb_angles(bvh, joints={"left_leg.elbow": "Bone_17"})
    with pytest.raises(InputError, match="no joint named 'LeftKnee'"):
        bvh_limb_angles(bvh, ("left_leg",), joints={"left_leg.knee": "LeftKnee"})


def test_a_helper_joint_at_the_elbow_is_skipped(tmp_path):
    """A zero-OFFSET joint between the upper arm and the elbow: the upper segment still
    starts at the upper-arm joint, whose rotation turns with it."""
    helper = []
    for name, parent, offset, ch in SKELETON:
        if name == "RightForeArm":
            helper += [
                ("RightElbowHelper", "RightArm", offset, ch),
                ("RightForeArm", "RightElbowHelper", (0.0, 0.0, 0.0), ch),
            ]
        else:
            helper.append((name, parent, offset, ch))
    frames = _random_limb_frames(np.random.default_rng(4), 6)
    plain = load_bvh(write_bvh(tmp_path / "plain.bvh", frames))
    bvh = load_bvh(write_bvh(tmp_path / "helper.bvh", frames, skeleton=helper))
    assert bvh.names[bvh_limb_joints(bvh)["right_arm.shoulder"]] == "RightArm"
    np.testing.assert_allclose(bvh_limb_angles(bvh), bvh_limb_angles(plain), atol=1e-9)


def _roll_frames(roll, bend, side="Right"):
    """The arm hanging, the upper arm rolled about its own axis by `roll` (its joint's X
    axis, along the bone) and the elbow bent forward by `bend` (a hinge), degrees."""
    sign = 1.0 if side == "Right" else -1.0
    return [
        {
            f"{side}Arm": {"Zrotation": 90.0 * sign, "Xrotation": float(r)},
            f"{side}ForeArm": {"Yrotation": float(b) * sign},
        }
        for r, b in zip(roll, bend, strict=True)
    ]


def test_rotation_twist_is_the_upper_arm_roll_and_the_forearm_convention(tmp_path):
    """Rotations see the roll of a straight arm, positions cannot (they hold the last
    measured value); on the bent frames both give the forearm's twist (a hinge elbow)."""
    roll = np.r_[np.linspace(0.0, 60.0, 10), np.linspace(70.0, -40.0, 12)]
    bend = np.r_[np.full(10, 40.0), np.zeros(12)]
    bvh = load_bvh(write_bvh(tmp_path / "roll.bvh", _roll_frames(roll, bend)))
    rot = bvh_arm_angles(bvh)
    pos = bvh_arm_angles(bvh, twist="positions")
    np.testing.assert_allclose(rot[:, [0, 1, 3]], pos[:, [0, 1, 3]], atol=1e-9)
    # the roll about the bone (local +X, the bone points along local -X) turns the twist,
    # which is right-handed about the upper arm, the other way
    np.testing.assert_allclose(rot[:, 2] - rot[0, 2], -(roll - roll[0]), atol=1e-6)
    np.testing.assert_allclose(rot[:10, 2], pos[:10, 2], atol=1e-6)
    np.testing.assert_allclose(pos[10:, 2], pos[9, 2], atol=1e-9)
    # the hanging arm's forearm bent forward: twist 0 before the roll
    assert _wrap(rot[0, 2]) == pytest.approx(0.0, abs=1e-6)
    # mirrored on the left arm: the same angles
    left = bvh_arm_angles(
        load_bvh(write_bvh(tmp_path / "left.bvh", _roll_frames(roll, bend, "Left"))), "left"
    )
    np.testing.assert_allclose(left, rot, atol=1e-6)


def test_rotation_twist_of_a_limb_that_never_bends(tmp_path):
    """Straight throughout: positions give no twist at all, rotations the roll (from a
    fixed axis of the upper-arm joint), without accumulating turns."""
    roll = 150.0 * np.sin(np.linspace(0.0, 4 * np.pi, 40))
    bvh = load_bvh(write_bvh(tmp_path / "straight.bvh", _roll_frames(roll, np.zeros(40))))
    rot = bvh_arm_angles(bvh)
    np.testing.assert_allclose(bvh_arm_angles(bvh, twist="positions")[:, 2], 0.0)
    # through +-150 degrees of roll (a 300 degree span): continuous, back where it began
    np.testing.assert_allclose(rot[:, 2] - rot[0, 2], -(roll - roll[0]), atol=1e-6)


def test_rotation_twist_needs_the_joint_that_holds_the_segment(tmp_path):
    """Naming the clavicle as the shoulder: the upper arm turns in its frame, so its
    rotation cannot give the twist (positions can)."""
    frames = _random_limb_frames(np.random.default_rng(5), 6)
    bvh = load_bvh(write_bvh(tmp_path / "clav.bvh", frames))
    joints = {"right_arm.shoulder": "RightShoulder"}
    with pytest.raises(InputError, match="does not turn with it"):
        bvh_limb_angles(bvh, joints=joints)
    assert bvh_limb_angles(bvh, joints=joints, twist="positions").shape == (6, 4)


# --- datasets -------------------------------------------------------------------------

RATE = 60.0
N_SAMPLES = 30  # per repetition: the canonical test size (conftest.CANON_N), shared compiles


def _gesture_frames(kind, reps, rest_s=1.0, dur_s=1.2, lead_s=1.0):
    """Repetitions of a right-arm gesture from the hanging arm, at RATE Hz, with rest
    between: "front" raises the arm forward 80 degrees and bends the elbow 40, "side"
    raises it sideways 75 degrees. Returns (frames, [start, stop) frame of each)."""
    frames, spans = [], []

    def still(seconds):
        frames.extend({"RightArm": {"Zrotation": 90.0}} for _ in range(int(seconds * RATE)))

    still(lead_s)
    for _ in range(reps):
        start = len(frames)
        for t in np.arange(int(dur_s * RATE)) / RATE:
            b = 0.5 * (1.0 - np.cos(2 * np.pi * t / dur_s))
            if kind == "front":
                frames.append(
                    {
                        "RightArm": {"Zrotation": 90.0, "Yrotation": 80.0 * b},
                        "RightForeArm": {"Yrotation": 40.0 * b},
                    }
                )
            else:
                frames.append({"RightArm": {"Zrotation": 90.0 - 75.0 * b}})
        spans.append((start, len(frames)))
        still(rest_s)
    return frames, spans


def test_dataset_from_one_file_of_repetitions(tmp_path):
    frames, spans = _gesture_frames("front", 4)
    path = write_bvh(tmp_path / "raise_front.bvh", frames, frame_time=1 / RATE)
    ds = bvh_dataset(path, n=N_SAMPLES, limbs=("right_arm", "right_leg"))
    assert ds.names == ("raise_front",)
    assert ds.counts.tolist() == [4]
    assert ds.X.shape == (1, 4, N_SAMPLES, 8)
    assert ds.limbs == ("right_arm", "right_leg")
    assert ds.meta["extra"]["source"] == "BVH" and ds.meta["extra"]["layout"] == "file"
    assert ds.skipped == ()
    x = ds.repetitions(0)
    # each repetition raises the arm from hanging to 10 degrees below forward and back
    np.testing.assert_allclose(x[:, :, 0].max(axis=1), -10.0, atol=1.0)
    assert np.all(x[:, [0, -1], 0] < -80)
    np.testing.assert_allclose(x[:, :, 3].max(axis=1), 40.0, atol=1.0)
    # the leg stands still: elevation -90, knee straight
    np.testing.assert_allclose(x[:, :, 4], -90.0, atol=1e-6)
    np.testing.assert_allclose(x[:, :, 7], 0.0, atol=1e-6)
    # the manifest: the file, and frames around each true repetition
    for row, (a, b) in zip(ds.manifest, spans, strict=True):
        assert row.source == "raise_front.bvh" and row.gesture == "raise_front"
        assert abs(row.start - a) <= 0.2 * RATE and abs(row.stop - b) <= 0.2 * RATE
    # the default limb set: the paper's one arm
    assert bvh_dataset(path, n=N_SAMPLES).X.shape == (1, 4, N_SAMPLES, 4)


def test_dataset_from_a_manifest_folder_with_a_bad_file(tmp_path):
    a, _ = _gesture_frames("front", 3)
    write_bvh(tmp_path / "a.bvh", a, frame_time=1 / RATE)
    front, _ = _gesture_frames("front", 2, lead_s=1.0)
    side, _ = _gesture_frames("side", 2, lead_s=0.5)
    (tmp_path / "takes").mkdir()
    write_bvh(tmp_path / "takes" / "b.bvh", front + side, frame_time=1 / RATE)
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    write_bvh(tmp_path / "unlabelled.bvh", a, frame_time=1 / RATE)
    k = len(front)
    (tmp_path / "manifest.csv").write_text(
        "file,gesture,subject,start,stop\n"
        "a.bvh,front,s1,,\n"
        f"takes/b.bvh,front,s2,0,{k}\n"
        f"takes/b.bvh,side,s2,{k},{k + len(side)}\n"
        "broken.bvh,side,s3,,\n"
        "missing.bvh,side,s3,,\n"
        f"a.bvh,side,s1,0,{len(a) + 5}\n"
    )
    ds = bvh_dataset(tmp_path, n=N_SAMPLES, limbs=("right_arm",))
    assert ds.names == ("front", "side")
    assert ds.counts.tolist() == [5, 2]
    assert ds.X.shape == (2, 5, N_SAMPLES, 4)
    assert np.isnan(ds.X[1, 2:]).all()
    rows = {(r.gesture, r.index): r for r in ds.manifest}
    assert rows["front", 0].source == "a.bvh" and rows["front", 0].subject == "s1"
    assert rows["front", 3].source == "takes/b.bvh" and rows["front", 3].stop <= k
    assert rows["side", 0].source == "takes/b.bvh" and rows["side", 0].start >= k
    # the side raise, to 15 degrees below horizontal: swing vector (0, -90 sin 15, 90 cos 15)
    side_x = ds.repetitions("side")
    np.testing.assert_allclose(side_x[:, :, 0].max(axis=1), -90 * np.sin(np.pi / 12), atol=1.0)
    np.testing.assert_allclose(side_x[:, :, 1].max(axis=1), 90 * np.cos(np.pi / 12), atol=1.0)
    skipped = {s.path.name: s.reason for s in ds.skipped}
    assert set(skipped) == {"broken.bvh", "missing.bvh", "a.bvh"}
    assert "no MOTION section" in skipped["broken.bvh"]
    assert "not found" in skipped["missing.bvh"]
    assert "past the file's" in skipped["a.bvh"] and "line 7" in skipped["a.bvh"]
    assert ds.meta["extra"]["notes"] == ["unlabelled.bvh: not in manifest.csv, left out"]


def test_dataset_from_a_folder_without_manifest(tmp_path):
    """A file is one gesture named after its stem; a sub-folder one gesture named after it,
    its files the takes."""
    front, _ = _gesture_frames("front", 3)
    side, _ = _gesture_frames("side", 2)
    write_bvh(tmp_path / "wave.bvh", front, frame_time=1 / RATE)
    (tmp_path / "raise").mkdir()
    write_bvh(tmp_path / "raise" / "take1.bvh", side, frame_time=1 / RATE)
    write_bvh(tmp_path / "raise" / "take2.bvh", side, frame_time=1 / RATE)
    ds = bvh_dataset(tmp_path, n=N_SAMPLES)
    assert dict(zip(ds.names, ds.counts.tolist(), strict=True)) == {"wave": 3, "raise": 4}
    assert {r.source for r in ds.manifest} == {"wave.bvh", "raise/take1.bvh", "raise/take2.bvh"}
    assert ds.meta["extra"]["layout"] == "folders"


@pytest.mark.parametrize(
    "manifest, match",
    [
        ("file,gesture,take\na.bvh,x,1\n", "header"),
        ("file,subject\na.bvh,s\n", "header"),
        ("file,gesture,start\na.bvh,x,3\n", "both start and stop"),
        ("file,gesture,start,stop\na.bvh,x,5,5\n", "line 2: start '5', stop '5'"),
        ("file,gesture,start,stop\na.bvh,x,1.5,9\n", "line 2: start"),
        ("file,gesture\n,x\n", "line 2"),
        ("file,gesture\n", "no rows"),
    ],
)
def test_bad_manifest_is_an_error(tmp_path, manifest, match):
    frames, _ = _gesture_frames("front", 1)
    write_bvh(tmp_path / "a.bvh", frames, frame_time=1 / RATE)
    (tmp_path / "manifest.csv").write_text(manifest)
    with pytest.raises(InputError, match=match):
        bvh_dataset(tmp_path)


def test_dataset_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        bvh_dataset(tmp_path / "none")
    with pytest.raises(InputError, match="no .bvh files"):
        bvh_dataset(tmp_path)
    (tmp_path / "bad.bvh").write_text("nothing")
    with pytest.raises(InputError, match="no BVH recording could be used.*bad.bvh"):
        bvh_dataset(tmp_path)
    still = [{"RightArm": {"Zrotation": 90.0}}] * 200
    write_bvh(tmp_path / "still.bvh", still, frame_time=1 / RATE)
    with pytest.raises(InputError, match="no gesture found"):
        bvh_dataset(tmp_path)


def test_dataset_of_a_still_limb_is_cut_by_the_moving_ones(tmp_path):
    """The recording is segmented by every limb's motion: a leg-only dataset of an arm
    gesture still has the four repetitions (of a standing leg)."""
    frames, _ = _gesture_frames("front", 4)
    path = write_bvh(tmp_path / "raise.bvh", frames, frame_time=1 / RATE)
    ds = bvh_dataset(path, n=N_SAMPLES, limbs="left_leg")
    assert ds.counts.tolist() == [4] and ds.X.shape == (1, 4, N_SAMPLES, 4)
    np.testing.assert_allclose(ds.X[..., 0], -90.0, atol=1e-6)
    arm = bvh_dataset(path, n=N_SAMPLES)  # the default limb set cuts the same repetitions
    assert [r.start for r in ds.manifest] == [r.start for r in arm.manifest]


def test_the_end_joint_is_the_nearest_one_named_like_it(tmp_path):
    """CMU's 3dsMax-friendly skeleton has RightWrist and below it rhand: the wrist is the
    nearer one, though "rHand" comes first among the names."""
    names = SCHEMES["cmu-3dsmax"]
    skeleton = [
        *SKELETON,
        ("rhand", "RightHand", (-1.5, 0.0, 0.0), "Zrotation Yrotation Xrotation"),
    ]
    end_sites = {**END_SITES, "rhand": END_SITES["RightHand"]}
    del end_sites["RightHand"]
    frames = [
        dict(f, rhand={"Yrotation": 70.0}) for f in _random_limb_frames(np.random.default_rng(6), 4)
    ]
    bvh = load_bvh(
        write_bvh(
            tmp_path / "max.bvh",
            frames,
            rename=lambda n: names.get(n, n),
            skeleton=skeleton,
            end_sites=end_sites,
        )
    )
    idx = bvh_limb_joints(bvh)
    assert bvh.names[idx["right_arm.wrist"]] == "RightWrist"
    assert bvh.names[idx["right_arm.shoulder"]] == "RightShoulder"
    plain = load_bvh(
        write_bvh(tmp_path / "plain.bvh", frames, skeleton=skeleton, end_sites=end_sites)
    )
    np.testing.assert_allclose(bvh_limb_angles(bvh), bvh_limb_angles(plain), atol=1e-9)


def test_dataset_of_an_upper_body_skeleton(tmp_path):
    """No legs: the arm's dataset is cut by the arms' motion; a leg set names the knee."""
    upper = [j for j in SKELETON if "Leg" not in j[0] and "Foot" not in j[0]]
    ends = {k: v for k, v in END_SITES.items() if "Foot" not in k}
    frames, _ = _gesture_frames("front", 3)
    path = write_bvh(
        tmp_path / "upper.bvh", frames, frame_time=1 / RATE, skeleton=upper, end_sites=ends
    )
    ds = bvh_dataset(path, n=N_SAMPLES, limbs=("right_arm", "left_arm"))
    assert ds.counts.tolist() == [3] and ds.X.shape == (1, 3, N_SAMPLES, 8)
    with pytest.raises(InputError, match="right knee") as err:
        bvh_dataset(path, n=N_SAMPLES, limbs="right_leg")
    assert "upper.bvh" in str(err.value)


@pytest.mark.slow
def test_gesture_prims_run_on_a_bvh_folder_end_to_end(tmp_path, capsys):
    """A config with `source = "bvh"` through `gesture-prims run` (the console script's
    own function, in this process): two gestures named in a manifest, both arms' and a
    leg's angles (D = 12), every placement method, the report and its figures."""
    import json

    from gesture_prims._cli import main

    folder = tmp_path / "mocap"
    folder.mkdir()
    for kind in ("front", "side"):
        frames, _ = _gesture_frames(kind, 5)
        write_bvh(folder / f"s1_{kind}.bvh", frames, frame_time=1 / RATE)
    (folder / "manifest.csv").write_text(
        "file,gesture,subject\ns1_front.bvh,raise front,s1\ns1_side.bvh,raise side,s1\n"
    )
    config = tmp_path / "bvh.toml"
    config.write_text(
        '[dataset]\nsource = "bvh"\npath = "mocap"\n'
        'limbs = ["right_arm", "left_arm", "right_leg"]\n'
        "[resampling]\nn = 30\n"
        # 5 repetitions of 12 angles: the "det" density's covariance is
        # singular, which this plumbing test accepts on purpose
        "[primitives]\nk_max = 4\nexhaustive_k = 2\nn_starts = 2\n"
        "allow_singular = true\n"
        '[output]\nfigure_gesture = "raise front"\n'
    )
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out)]) == 0, capsys.readouterr().err
    res = json.loads((out / "results.json").read_text())
    assert res["limbs"] == ["right_arm", "left_arm", "right_leg"]
    assert [(g["name"], g["repetitions"]) for g in res["gestures"]] == [
        ("raise front", 5),
        ("raise side", 5),
    ]
    for g in res["gestures"]:
        for name in ("greedy/det", "local/det", "gradient/det", "exhaustive/det"):
            rms = g["variants"][name]["rms_degrees"]
            assert rms[0] > rms[-1] >= 0  # primitives rebuild the gesture
    assert (out / "figures" / "fig7_error.png").is_file()
    assert len(list((out / "figures").glob("poses_*.png"))) == 2
    assert "right_leg" in (out / "report.md").read_text()
