"""Limbs and limb sets: which four angles a column of `(T, D)` holds.

A limb is a three-joint chain seen from the body: an arm (shoulder, elbow, wrist)
or a leg (hip, knee, ankle). Each gives the paper's four angles (elevation,
azimuth, twist of the upper segment in the torso frame, flexion of the middle
joint), with the left limbs mirrored so they read like the right ones. A limb
set concatenates its limbs' four angles in the order given: `D = 4 x L`.

The legs use the torso frame too, so a hip angle is the thigh relative to the
trunk (a bow raises both thighs forward, as the hips flex); elevation -90 is the
standing leg, the knee's flexion 0 a straight leg.
"""

from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import Float

from .._errors import InputError
from ._angles import ANGLE_NAMES, MIN_FLEXION, arm_angles

LIMBS = ("right_arm", "left_arm", "right_leg", "left_leg")
"""Every limb, in a fixed order."""
DEFAULT_LIMBS = ("right_arm",)
"""The paper's limb set: one arm."""
TWIST_PERIOD = 360.0
"""The twist's period, degrees: the one angle the trajectory statistics wrap."""
AZIMUTH_PERIOD = 360.0
"""The azimuth's range, degrees (-180 to 180, its ends meeting pointing backwards, where
no gesture goes): linear for the trajectory statistics, circular for the recognition
models and DTW (`limb_periods(..., azimuth=True)`). Elevation and flexion are linear."""


def check_limbs(limbs: Sequence[str] | str, name: str = "limbs") -> tuple[str, ...]:
    """`limbs` as a tuple of known, distinct limb names (a single name is a set of one)."""
    if isinstance(limbs, str):
        limbs = (limbs,)
    try:
        out = tuple(limbs)
    except TypeError:
        raise InputError(
            f"{name}: expected a limb name or a sequence of them from {list(LIMBS)}, got {limbs!r}"
        ) from None
    if not out:
        raise InputError(f"{name}: expected at least one of {list(LIMBS)}, got none")
    bad = [x for x in out if x not in LIMBS]
    if bad:
        raise InputError(f"{name}: unknown limb(s) {bad}; expected some of {list(LIMBS)}")
    if len(set(out)) != len(out):
        raise InputError(f"{name}: {list(out)} names a limb twice; expected distinct limbs")
    return out


def limb_angle_names(limbs: Sequence[str] | str = DEFAULT_LIMBS) -> tuple[str, ...]:
    """The `D = 4 x L` column names of a limb set: `ANGLE_NAMES` for the paper's one
    right arm, else ``"<limb>.<angle>"``, e.g. ``"right_leg.flexion"``."""
    limbs = check_limbs(limbs)
    if limbs == DEFAULT_LIMBS:
        return ANGLE_NAMES
    return tuple(f"{limb}.{a}" for limb in limbs for a in ANGLE_NAMES)


def limb_periods(
    limbs: Sequence[str] | str = DEFAULT_LIMBS, *, azimuth: bool = False
) -> tuple[float | None, ...]:
    """The period of each of the `D` angles of a limb set, degrees, None where an angle is
    not periodic: `(None, None, 360, None)` per limb (only the twist is: `TWIST_PERIOD`);
    with `azimuth`, `(None, 360, 360, None)`, the azimuth circular too (`AZIMUTH_PERIOD`,
    as the recognition models and DTW take it)."""
    periods = {"twist": TWIST_PERIOD} | ({"azimuth": AZIMUTH_PERIOD} if azimuth else {})
    return tuple(periods.get(a) for _ in check_limbs(limbs) for a in ANGLE_NAMES)


def limb_columns(limbs: Sequence[str] | str, among: Sequence[str] | str = LIMBS) -> np.ndarray:
    """The columns of `limbs`' angles in angles of the limb set `among`, `(4 x L,)` int:
    e.g. the right leg's four in the `(T, 16)` angles of every limb."""
    limbs, among = check_limbs(limbs), check_limbs(among, "among")
    missing = [x for x in limbs if x not in among]
    if missing:
        raise InputError(f"limbs: {missing} not among {list(among)}")
    return np.concatenate([np.arange(4) + 4 * among.index(limb) for limb in limbs])


def limbs_from_angle_names(names: Sequence[str]) -> tuple[str, ...]:
    """The limb set whose `limb_angle_names` are `names`; `InputError` if there is none."""
    if isinstance(names, str) or not isinstance(names, Sequence | np.ndarray):
        raise InputError(f"names: expected a sequence of angle names, got {names!r}")
    names = tuple(str(n) for n in names)
    if names == ANGLE_NAMES:
        return DEFAULT_LIMBS
    if len(names) % 4 == 0 and names:
        limbs = tuple(n.partition(".")[0] for n in names[::4])
        if (
            all(x in LIMBS for x in limbs)
            and len(set(limbs)) == len(limbs)
            and limb_angle_names(limbs) == names
        ):
            return limbs
    raise InputError(
        f"angle names {list(names)}: expected the four angles "
        f"{list(ANGLE_NAMES)} of each limb, named '<limb>.<angle>' with limbs "
        f"from {list(LIMBS)}"
    )


def leg_angles(
    body_rot: Float[np.ndarray, "T 3 3"],
    hip: Float[np.ndarray, "T 3"],
    knee: Float[np.ndarray, "T 3"],
    ankle: Float[np.ndarray, "T 3"],
    thigh_rot: Float[np.ndarray, "T 3 3"] | None = None,
    twist_axis: int = 2,
    mirror: bool = False,
    min_flexion: float = MIN_FLEXION,
) -> Float[np.ndarray, "T 4"]:
    """The four leg angles (elevation, azimuth, twist of the thigh, knee flexion), degrees.

    The same chain and conventions as `arm_angles`, hip for shoulder, knee for elbow,
    ankle for wrist, in the torso frame `body_rot` (forward, right, down as columns):
    elevation -90 is the standing leg, 0 the thigh raised forward; the twist is the
    thigh's rotation, defined by the shank (or by `thigh_rot`, a sensor on the thigh)
    and measured only where the knee bends `min_flexion` degrees or more; flexion 0 is
    a straight knee. `mirror=True` for a left leg.

    **Returns:** `(T, 4)` degrees.
    """
    try:
        return arm_angles(
            body_rot,
            hip,
            knee,
            ankle,
            upper_arm_rot=thigh_rot,
            twist_axis=twist_axis,
            mirror=mirror,
            min_flexion=min_flexion,
        )
    except InputError as err:  # name the leg's arguments, not arm_angles'
        name, sep, rest = str(err).partition(": ")
        raise InputError(f"{_LEG_NAMES.get(name, name)}{sep}{rest}") from None


_LEG_NAMES = {
    "torso_rot": "body_rot",
    "shoulder": "hip",
    "elbow": "knee",
    "wrist": "ankle",
    "upper_arm_rot": "thigh_rot",
    "shoulder->elbow": "hip->knee",
    "elbow->wrist": "knee->ankle",
}
"""`arm_angles`' argument names in its messages -> `leg_angles`'."""


def limb_set_angles(
    body_rot: Float[np.ndarray, "T 3 3"],
    chains: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
    min_flexion: float = MIN_FLEXION,
    upper_rots: Mapping[str, np.ndarray] | None = None,
    twist_axis: int = 2,
) -> Float[np.ndarray, "T D"]:
    """The `(T, 4 x L)` angles of a limb set from joint positions.

    **Arguments:**

    - `body_rot`: `(T, 3, 3)` torso axes (forward, right, down) as columns.
    - `chains`: for each limb of the set, its `(upper, middle, end)` joint positions,
      each `(T, 3)`: shoulder, elbow, wrist or hip, knee, ankle.
    - `limbs`: the limb set, in column order; the left limbs are mirrored.
    - `min_flexion`: as for `arm_angles`.
    - `upper_rots`: optional attitudes `(T, 3, 3)` of a limb's upper segment (a sensor
      on it, a BVH joint), by limb; their column `twist_axis` defines that limb's twist
      (`arm_angles`' `upper_arm_rot`).

    **Returns:** `(T, 4 x L)` degrees, limb after limb, `limb_angle_names(limbs)` order.
    """
    limbs = check_limbs(limbs)
    if not isinstance(chains, Mapping):
        raise InputError(
            f"chains: expected a mapping from limb name to (upper, middle, end) "
            f"joint positions, got {type(chains).__name__}"
        )
    if upper_rots is not None and not isinstance(upper_rots, Mapping):
        raise InputError(
            f"upper_rots: expected None or a mapping from limb name to (T, 3, 3) "
            f"attitudes, got {type(upper_rots).__name__}"
        )
    upper_rots = dict(upper_rots or {})
    out = []
    for limb in limbs:
        if limb not in chains:
            raise InputError(f"chains: no joints for {limb!r}; expected {list(limbs)}")
        joints = chains[limb]
        if not isinstance(joints, tuple | list) or len(joints) != 3:
            raise InputError(
                f"chains[{limb!r}]: expected (upper, middle, end) joint "
                f"positions, three (T, 3) arrays, got {type(joints).__name__}"
            )
        a, b, c = joints
        try:
            out.append(
                arm_angles(
                    body_rot,
                    a,
                    b,
                    c,
                    upper_arm_rot=upper_rots.get(limb),
                    twist_axis=twist_axis,
                    mirror=limb.startswith("left"),
                    min_flexion=min_flexion,
                )
            )
        except InputError as err:
            raise InputError(f"{limb}: {err}") from err
    return np.concatenate(out, axis=-1)
