"""Tests of the BVH reader and the arm angles of CMU-style skeletons, on files written here."""

import numpy as np
import pytest

from gesture_prims._errors import InputError
from gesture_prims.io import bvh_arm_angles, bvh_arm_joints, load_bvh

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
]
END_SITES = {"Head": (0.0, 1.0, 0.0), "LeftHand": (1.5, 0.0, 0.0),
             "RightHand": (-1.5, 0.0, 0.0), "RightLeg": (0.0, -8.0, 0.0)}


def _hierarchy(skeleton=SKELETON, rename=lambda n: n):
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
        if name in END_SITES:
            e = END_SITES[name]
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(skeleton[0][0], 0, root=True)
    return lines


def write_bvh(path, frames, frame_time=1 / 120, rename=lambda n: n):
    """`frames`: a list of dicts joint -> {"Xrotation": deg, ...} (and "pos" for the root)."""
    lines = _hierarchy(rename=rename)
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time:.6f}"]
    for f in frames:
        values = list(f.get("pos", (0.0, 0.0, 0.0)))
        for name, _, _, ch in SKELETON:
            values += [f.get(name, {}).get(c, 0.0) for c in ch.split()]
        lines.append(" ".join(f"{v:.6f}" for v in values))
    path.write_text("\n".join(lines) + "\n")
    return path


def _axis_matrix(axis, deg):
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def reference_positions(frame):
    """World positions by homogeneous 4x4 transforms, one joint at a time:
    M = M_parent @ Translate(offset [+ root position]) @ Rotate(channels in order)."""
    world = {}
    out = {}
    for name, parent, offset, ch in SKELETON:
        m = np.eye(4)
        m[:3, 3] = np.asarray(offset) + (np.asarray(frame.get("pos", (0, 0, 0)))
                                         if parent is None else 0.0)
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
        names + [f"{n}_End" for n in END_SITES], key=lambda n: _order(n, names))
    assert bvh.positions.shape == (6, len(names) + len(END_SITES), 3)
    assert bvh.frame_time == pytest.approx(0.01)
    np.testing.assert_allclose(bvh.times, 0.01 * np.arange(6))
    assert bvh.parents[0] == -1 and bvh.names[bvh.parents[bvh.index("RightForeArm")]] == "RightArm"
    for t, f in enumerate(frames):
        ref = reference_positions(f)
        for name, p in ref.items():
            np.testing.assert_allclose(bvh.positions[t, bvh.index(name)], p, atol=1e-4)
    rot = bvh.rotations
    np.testing.assert_allclose(np.swapaxes(rot, -1, -2) @ rot, np.broadcast_to(np.eye(3),
                               rot.shape), atol=1e-12)


def _order(name, names):
    """Hierarchy order of `names` with each End Site right after its joint's subtree."""
    order = {"Hips": 0, "LowerBack": 1, "Spine": 2, "Spine1": 3, "Neck": 4, "Head": 5,
             "Head_End": 6, "LeftShoulder": 7, "LeftArm": 8, "LeftForeArm": 9, "LeftHand": 10,
             "LeftHand_End": 11, "RightShoulder": 12, "RightArm": 13, "RightForeArm": 14,
             "RightHand": 15, "RightHand_End": 16, "RightUpLeg": 17, "RightLeg": 18,
             "RightLeg_End": 19}
    return order[name]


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
    ({"RightArm": {"Yrotation": 90.0}, "RightForeArm": {"Zrotation": -90.0}},
     {"elevation": 0.0, "azimuth": 0.0, "flexion": 90.0, "twist": 0.0}),
    ({"RightArm": {"Zrotation": 90.0}, "RightForeArm": {"Yrotation": -45.0}},
     {"elevation": -90.0, "flexion": 45.0}),
]
INDEX = {"elevation": 0, "azimuth": 1, "twist": 2, "flexion": 3}


@pytest.mark.parametrize("turn", [0.0, 73.0])
def test_arm_angles_of_known_poses(tmp_path, turn):
    """The body turned about the vertical and moved does not change the angles."""
    frames = [dict(pose, Hips={"Yrotation": turn}, pos=(5.0, 30.0, -7.0)) for pose, _ in POSES]
    bvh = load_bvh(write_bvh(tmp_path / "poses.bvh", frames))
    angles = bvh_arm_angles(bvh)
    assert angles.shape == (len(POSES), 4)
    for t, (_, want) in enumerate(POSES):
        for key, value in want.items():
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
    bvh = load_bvh(write_bvh(tmp_path / "odd.bvh", frames,
                             rename=lambda n: n.replace("RightForeArm", "R_Bone7")))
    with pytest.raises(InputError, match="right elbow"):
        bvh_arm_angles(bvh)
    with pytest.raises(InputError, match="side"):
        bvh_arm_angles(bvh, side="both")


def _bvh_text(tmp_path):
    return (write_bvh(tmp_path / "ok.bvh", [{}, {}])).read_text()


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace("MOTION", "MOTIONS"), "no MOTION"),
    (lambda s: s.replace("Frames: 2", "Frames: 3"), "Frames: 3 but 2"),
    (lambda s: s.replace("Frame Time", "FrameTime"), "Frame Time"),
    (lambda s: s.replace("Xrotation", "Wrotation", 1), "unknown channel 'Wrotation'"),
    (lambda s: s.replace("OFFSET 0.000000 2.000000", "OFFSET zero 2.000000", 1), "'zero'"),
    (lambda s: s.replace("HIERARCHY", "HIERARCH"), "HIERARCHY"),
    (lambda s: s.rsplit("\n", 2)[0] + "\n" + s.rsplit("\n", 2)[1][:-9] + "\n", "values"),
    (lambda s: s.rsplit("\n", 2)[0] + "\n" + s.rsplit("\n", 2)[1].replace("0.000000", "x", 1)
     + "\n", "'x' is not a number"),
    (lambda s: s.rsplit("\n", 2)[0] + "\n" + s.rsplit("\n", 2)[1].replace("0.000000", "nan", 1)
     + "\n", "NaN"),
    (lambda s: s.replace("}\nMOTION", "\nMOTION", 1), "ends early"),
])
def test_bad_files_name_the_file(tmp_path, edit, match):
    path = tmp_path / "bad.bvh"
    path.write_text(edit(_bvh_text(tmp_path)))
    with pytest.raises(InputError, match=match) as err:
        load_bvh(path)
    assert str(path) in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_bvh(tmp_path / "none.bvh")
