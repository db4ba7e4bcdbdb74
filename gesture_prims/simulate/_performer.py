"""Subjects performing the eight gestures: continuous angle streams with ground truth.

A subject has a body (upper-arm and forearm lengths, shoulder offset), a
personal version of every key pose and a personal speed. A session is rest,
then every gesture repeated with natural variation (key poses, timing, holds),
with rest between repetitions, sampled at `rate` Hz. Movements between poses
follow minimum-jerk profiles (`10 s^3 - 15 s^4 + 6 s^5`), the classic model of
human point-to-point reaching; rest carries a slow drift and a small tremor.
"""

from dataclasses import dataclass

import numpy as np

from ._gestures import GESTURES, REST, Gesture


@dataclass(frozen=True)
class Subject:
    """A simulated person.

    - `name`: e.g. ``"s1"``.
    - `upper_len`, `fore_len`: segment lengths, cm.
    - `shoulder_offset`: shoulder sensor relative to the torso sensor in the torso
      frame (forward, right, down), cm.
    - `speed`: duration factor (> 1 is slower).
    - `pose_offsets`: `(8, 4, 4)` personal offsets of up to four key poses of each
      gesture, degrees.
    """

    name: str
    upper_len: float
    fore_len: float
    shoulder_offset: tuple[float, float, float]
    speed: float
    pose_offsets: np.ndarray


def make_subjects(n: int, rng: np.random.Generator) -> list[Subject]:
    """`n` subjects with different bodies, key poses and speeds."""
    return [
        Subject(
            name=f"s{i + 1}",
            upper_len=float(rng.uniform(26.0, 34.0)),
            fore_len=float(rng.uniform(23.0, 30.0)),
            shoulder_offset=(
                float(rng.normal(0, 1.0)),
                float(rng.uniform(16, 21)),
                float(-rng.uniform(36, 44)),
            ),
            speed=float(rng.uniform(0.8, 1.25)),
            pose_offsets=rng.normal(scale=[5.0, 5.0, 8.0, 6.0], size=(len(GESTURES), 4, 4)),
        )
        for i in range(n)
    ]


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return s**3 * (10 - 15 * s + 6 * s**2)


def _clip_pose(p: np.ndarray) -> np.ndarray:
    p = p.copy()
    p[1] = np.clip(p[1], -80, 95)  # never reach behind the back
    p[3] = np.clip(p[3], 2.0, 150.0)
    return p


def _waypoints(gesture: Gesture, g: int, subject: Subject, rng, rest: np.ndarray):
    """(pose, move seconds, hold seconds) for one repetition, starting from `rest`."""
    base = gesture.duration * subject.speed * rng.normal(1.0, 0.06)
    total_move = sum(p.move for p in gesture.poses)
    out = []
    for j, kp in enumerate(gesture.poses):
        last = j == len(gesture.poses) - 1
        if last:
            pose = rest + rng.normal(scale=1.5, size=4)
        else:
            pose = (
                np.asarray(kp.angles)
                + subject.pose_offsets[g, j]
                + rng.normal(scale=[2.5, 2.5, 4.0, 3.0])
            )
        move = base * kp.move / total_move * rng.normal(1.0, 0.05)
        hold = max(0.0, kp.hold * rng.normal(1.0, 0.2))
        out.append((_clip_pose(pose), move, hold))
    return out


@dataclass(frozen=True)
class Session:
    """One subject's continuous performance.

    - `times`: `(T,)` frame times, seconds.
    - `angles`: `(T, 4)` true arm angles, degrees.
    - `segments`: `(M, 3)` int: gesture index, start frame, stop frame (exclusive)
      of every repetition, in order.
    - `subject`: the `Subject`.
    """

    times: np.ndarray
    angles: np.ndarray
    segments: np.ndarray
    subject: Subject


def perform(
    subject: Subject,
    gestures: list[int],
    reps: int,
    rng: np.random.Generator,
    rate: float = 25.0,
    rest_range: tuple[float, float] = (1.0, 2.0),
) -> Session:
    """A session: for each gesture index in `gestures`, `reps` repetitions, with rest
    (a random duration in `rest_range` seconds) before, between and after."""
    dt = 1.0 / rate
    pieces: list[np.ndarray] = []
    segments = []
    rest = np.asarray(REST) + rng.normal(scale=[2.0, 2.0, 5.0, 2.0])
    n_frames = 0

    def rest_for(seconds: float, pose: np.ndarray) -> np.ndarray:
        n = max(1, int(round(seconds * rate)))
        drift = np.cumsum(rng.normal(scale=0.05, size=(n, 4)), axis=0)
        return pose + drift - drift.mean(0) + rng.normal(scale=0.15, size=(n, 4))

    pieces.append(rest_for(rng.uniform(*rest_range), rest))
    n_frames += len(pieces[-1])
    for g in gestures:
        for _ in range(reps):
            start = n_frames
            current = pieces[-1][-1].copy()
            for pose, move, hold in _waypoints(GESTURES[g], g, subject, rng, rest):
                n = max(2, int(round(move * rate)))
                s = _min_jerk(np.arange(1, n + 1) / n)[:, None]
                pieces.append(current + s * (pose - current))
                if hold > 0:
                    pieces.append(pose + rng.normal(scale=0.1, size=(int(round(hold * rate)), 4)))
                current = pose
                n_frames += sum(len(p) for p in pieces[-(2 if hold > 0 else 1) :])
            segments.append((g, start, n_frames))
            pieces.append(rest_for(rng.uniform(*rest_range), current))
            n_frames += len(pieces[-1])
    angles = np.concatenate(pieces)
    times = np.arange(len(angles)) * dt
    return Session(times, angles, np.asarray(segments, int), subject)
