"""The paper's eight one-arm gestures (section 2) as key poses in angle space.

A pose is (elevation, azimuth, twist, flexion) in degrees, the swing-twist
angles of `gesture_prims.kinematics` (elevation -90 hanging, 0 forward, +90
overhead; azimuth +90 pointing right; flexion 0 = straight elbow). Every
gesture starts and ends at rest, the arm hanging relaxed. Each key pose comes
with the share of the gesture's duration spent moving to it and a hold there
(a brief stop at a key pose, which segmentation must not split).
"""

from dataclasses import dataclass

REST = (-86.0, 4.0, 0.0, 12.0)


@dataclass(frozen=True)
class KeyPose:
    """One key pose: `angles` (elevation, azimuth, twist, flexion) degrees, `move` the
    relative duration of the movement into it, `hold` seconds held there."""

    angles: tuple[float, float, float, float]
    move: float = 1.0
    hold: float = 0.0


@dataclass(frozen=True)
class Gesture:
    """A gesture: its name, a one-line description (the paper's) and its key poses,
    between a start and an end at `REST`. `duration` is a typical length, seconds."""

    name: str
    description: str
    poses: tuple[KeyPose, ...]
    duration: float


GESTURES: tuple[Gesture, ...] = (
    Gesture(
        "stop",
        "Hand is moved up in front of the shoulder, and then forward (with a blocking "
        "attitude), and then lowered down.",
        (
            KeyPose((-45.0, 8.0, 10.0, 125.0), 1.0, 0.15),
            KeyPose((-2.0, 6.0, 20.0, 30.0), 0.8, 0.35),
            KeyPose(REST, 1.1),
        ),
        2.6,
    ),
    Gesture(
        "point_forward",
        "A stretched arm is raised to a horizontal position pointing forward, and then "
        "lowered down.",
        (KeyPose((0.0, 0.0, 0.0, 6.0), 1.0, 0.4), KeyPose(REST, 1.0)),
        2.2,
    ),
    Gesture(
        "point_right",
        "A stretched arm is raised to a horizontal position pointing right, and then lowered down.",
        (KeyPose((0.0, 88.0, 0.0, 6.0), 1.0, 0.4), KeyPose(REST, 1.0)),
        2.2,
    ),
    Gesture(
        "move_closer",
        "A stretched arm is raised to a horizontal position pointing forward while the "
        "palm is pointing upwards. The hand is then drawn to the chest, and lowered down.",
        (
            KeyPose((0.0, 4.0, 80.0, 8.0), 1.0, 0.25),
            KeyPose((-55.0, -25.0, 40.0, 140.0), 0.9, 0.2),
            KeyPose(REST, 1.0),
        ),
        3.0,
    ),
    Gesture(
        "move_away",
        "Hand is moved up in front of the shoulder while elbow is lifted high, and the hand "
        "is then moved forward while pointing down. The arm is then lowered down.",
        (
            KeyPose((-15.0, 55.0, -70.0, 130.0), 1.0, 0.2),
            KeyPose((-5.0, 20.0, -60.0, 45.0), 0.8, 0.25),
            KeyPose(REST, 1.0),
        ),
        2.8,
    ),
    Gesture(
        "move_right",
        "Right hand is moved up in front of the left shoulder. The arm is then stretched "
        "while moved all the way to the right, and then lowered down.",
        (
            KeyPose((-25.0, -45.0, 30.0, 120.0), 1.0, 0.2),
            KeyPose((-5.0, 85.0, 0.0, 10.0), 1.2, 0.2),
            KeyPose(REST, 1.0),
        ),
        3.0,
    ),
    Gesture(
        "move_left",
        "Same movement as Move right but backwards.",
        (
            KeyPose((-5.0, 85.0, 0.0, 10.0), 1.0, 0.2),
            KeyPose((-25.0, -45.0, 30.0, 120.0), 1.2, 0.2),
            KeyPose(REST, 1.0),
        ),
        3.0,
    ),
    Gesture(
        "raise_hand",
        "Hand raised to a position high over the head, and then lowered down.",
        (KeyPose((82.0, 12.0, 0.0, 15.0), 1.0, 0.35), KeyPose(REST, 1.1)),
        2.6,
    ),
)

GESTURE_NAMES: tuple[str, ...] = tuple(g.name for g in GESTURES)
