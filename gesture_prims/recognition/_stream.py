"""Recognition on a continuous stream: segment, and classify each gesture as it ends.

`StreamRecogniser.push(times, angles)` appends frames to a buffer of the last
`window_s` seconds and, every `hop_s` seconds of new data, runs
`segment_gestures` on the buffer. A segment is final once its stop lies
`settle_s` seconds before the newest frame, the arm is back near rest (within
`SegmentParams.rest_distance` of the rest pose at the segment's last frame or
after it: a stop at a key pose away from rest, e.g. the hold of "raise hand",
is not an end) and it does not start at the first frame of a trimmed buffer
(it could be cut). A final segment is resampled like the
training data, classified by the model, and reported once: a segment whose
midpoint lies before the end of the last reported one is the same gesture seen
again (its boundaries can move a frame or two as the rest estimate changes).

`recognise_recording(path, model)` replays a FASTRAK recording folder through
a recogniser; with `follow=True` it keeps reading the folder while the
recorder (``gesture-prims record``) appends to it, i.e. live recognition.
"""

import time
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from jaxtyping import ArrayLike, Float

from .._errors import InputError
from .._recordings import recording_angles
from .._resample import Spacing, resample
from .._segment import SegmentParams, segment_gestures, segment_params, segment_signals
from .._validate import Boundary, check_path


@dataclass(frozen=True)
class Event:
    """One recognised gesture.

    - `start`, `end`: seconds, the stream times of its first and last frame.
    - `frames`: `(start, stop)` frame indices into the whole stream, `[start, stop)`.
    - `label`: the class, or the model's `none_label` ("none of these").
    - `best`: the nearest class even when rejected.
    - `accepted`: False where the answer is "none of these".
    - `confidence`: `1 - d_best / d_second`, in [0, 1].
    - `scores`: `(C,)` the distance to every class (`classes` order).
    - `classes`: the model's class names.
    """

    start: float
    end: float
    frames: tuple[int, int]
    label: str
    best: str
    accepted: bool
    confidence: float
    scores: np.ndarray = field(repr=False)
    classes: tuple[str, ...] = field(repr=False)


class StreamRecogniser:
    """Segment a stream of arm angles and classify every gesture as it ends.

    **Arguments:**

    - `model`: a fitted `PrimitiveModel` (or any model with `classify(X)`, `n_samples`,
      `classes`), trained on repetitions resampled with `n_samples`, `spacing`, `boundary`.
    - `params`: `SegmentParams` for `segment_gestures` (None: the defaults);
      `**overrides` change single fields.
    - `window_s`: seconds of stream kept and segmented: longer than the longest gesture
      plus some rest around it.
    - `settle_s`: seconds of stream after a segment's end before it is reported.
    - `hop_s`: seconds of new stream between two segmentations.
    - `spacing`, `boundary`: the resampling of the training data (`resample`).
    """

    def __init__(
        self,
        model,
        params: SegmentParams | None = None,
        window_s: float = 20.0,
        settle_s: float = 0.5,
        hop_s: float = 0.25,
        spacing: str = "time",
        boundary: str = "not-a-knot",
        **overrides,
    ):
        missing = [a for a in ("classify", "n_samples", "classes") if not hasattr(model, a)]
        if missing:
            raise InputError(
                f"model: expected a fitted PrimitiveModel (or a model with "
                f"classify(X), n_samples and classes), got {type(model).__name__} "
                f"without {', '.join(missing)}"
            )
        self.model = model
        self.params = segment_params(params, **overrides)
        for name, value in (("window_s", window_s), ("settle_s", settle_s), ("hop_s", hop_s)):
            if not (np.isfinite(value) and value >= 0):
                raise InputError(f"{name}: expected seconds >= 0, got {value!r}")
        if window_s <= settle_s:
            raise InputError(
                f"window_s: expected more than settle_s = {settle_s} s, got {window_s}"
            )
        self.window_s, self.settle_s, self.hop_s = float(window_s), float(settle_s), float(hop_s)
        self.spacing, self.boundary = spacing, boundary
        # D from the model (a model without `n_angles`: the four arm angles)
        self.n_angles = int(getattr(model, "n_angles", 4))
        self.reset()

    def reset(self) -> None:
        """Forget the buffer and the reported gestures."""
        self._times = np.zeros(0)
        self._angles = np.zeros((0, self.n_angles))
        self._offset = 0  # stream index of the buffer's first frame
        self._trimmed = False
        self._last_end = -np.inf  # stream time of the end of the last reported gesture
        self._last_scan = -np.inf
        self.events: list[Event] = []

    def push(
        self,
        times: Float[ArrayLike, " T"] | float,
        angles: Float[ArrayLike, "T D"] | Float[ArrayLike, " D"],
    ) -> list[Event]:
        """Append frames and return the gestures that ended.

        **Arguments:** `times` `(T,)` seconds, increasing and after every frame pushed
        before; `angles` `(T, D)` degrees, D the model's `n_angles` (for an arm: elevation,
        azimuth, twist, flexion). One frame may be given as a scalar time and a `(D,)` row.

        **Returns:** the new `Event`s, in time order (also appended to `events`).
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        d = self.n_angles
        angles = np.asarray(angles, dtype=float)
        if angles.size == 0:
            angles = np.zeros((0, d))
        elif angles.ndim == 1:  # one frame
            angles = angles[None]
        if angles.shape != (times.shape[0], d):
            raise InputError(
                f"angles: expected shape ({times.shape[0]}, {d}) for "
                f"{times.shape[0]} frame time(s) of the model's {d} angles, got "
                f"{np.shape(angles)}"
            )
        if times.size == 0:
            return []
        if not np.all(np.isfinite(times)) or not np.all(np.isfinite(angles)):
            raise InputError("times, angles: expected finite numbers (drop incomplete frames)")
        previous = self._times[-1:] if self._times.size else times[:0]
        if np.any(np.diff(np.concatenate([previous, times])) <= 0):
            raise InputError(
                "times: expected strictly increasing seconds, after the frames pushed before"
            )
        self._times = np.concatenate([self._times, times])
        self._angles = np.concatenate([self._angles, angles])
        keep = self._times >= self._times[-1] - self.window_s
        first = int(np.argmax(keep))
        if first > 0:
            self._times, self._angles = self._times[first:], self._angles[first:]
            self._offset += first
            self._trimmed = True
        if self._times[-1] - self._last_scan < self.hop_s:
            return []
        return self._scan(final=False)

    def flush(self) -> list[Event]:
        """End of stream: report the gestures that ended, without waiting `settle_s`."""
        return self._scan(final=True) if self._times.size >= 3 else []

    def _scan(self, final: bool) -> list[Event]:
        t, a = self._times, self._angles
        self._last_scan = t[-1]
        if t.size < 3:
            return []
        segments = segment_gestures(t, a, self.params)
        if len(segments) == 0:
            return []
        dist = segment_signals(t, a, self.params).rest_distance
        new = []
        for s, e in segments:
            if s == 0 and self._trimmed:
                continue  # may be cut by the buffer's start
            if not final and (e >= t.size or t[e - 1] > t[-1] - self.settle_s):
                continue  # not settled yet
            if not final and dist[e - 1 :].min() > self.params.rest_distance:
                continue  # stopped away from rest: a hold at a key pose, not the end
            if 0.5 * (t[s] + t[e - 1]) <= self._last_end:
                continue  # already reported
            new.append(self._classify(int(s), int(e)))
            self._last_end = float(t[e - 1])
        self.events.extend(new)
        return new

    def _classify(self, s: int, e: int) -> Event:
        t, a = self._times[s:e], self._angles[s:e]
        x = np.asarray(
            # `spacing` and `boundary` are checked by `resample` itself
            resample(
                t,
                a,
                n=self.model.n_samples,
                spacing=typing.cast(Spacing, self.spacing),
                boundary=typing.cast(Boundary, self.boundary),
            )
        )
        rec = self.model.classify(x[None])
        return Event(
            start=float(t[0]),
            end=float(t[-1]),
            frames=(self._offset + s, self._offset + e),
            label=str(rec.labels[0]),
            best=str(rec.best[0]),
            accepted=bool(rec.accepted[0]),
            confidence=float(rec.confidence[0]),
            scores=rec.scores[0],
            classes=tuple(self.model.classes),
        )


def recognise_stream(
    recogniser: StreamRecogniser,
    times: Float[np.ndarray, " T"],
    angles: Float[np.ndarray, "T D"],
    chunk_s: float = 0.5,
) -> list[Event]:
    """Feed a whole stream in chunks of `chunk_s` seconds (as a live source would deliver
    it), flush at the end, and return every event."""
    if not isinstance(recogniser, StreamRecogniser):
        raise InputError(
            f"recogniser: expected a StreamRecogniser, got {type(recogniser).__name__}"
        )
    return _push_chunks(recogniser, times, angles, chunk_s) + recogniser.flush()


def _push_chunks(recogniser: StreamRecogniser, times, angles, chunk_s: float) -> list[Event]:
    times = np.asarray(times, dtype=float)
    if times.size == 0:
        return []
    if not chunk_s > 0:
        raise InputError(f"chunk_s: expected seconds > 0, got {chunk_s!r}")
    edges = np.searchsorted(times, np.arange(times[0], times[-1] + chunk_s, chunk_s)[1:])
    events: list[Event] = []
    for lo, hi in zip(
        np.concatenate([[0], edges]), np.concatenate([edges, [len(times)]]), strict=True
    ):
        if hi > lo:
            events += recogniser.push(times[lo:hi], angles[lo:hi])
    return events


def recognise_recording(
    path,
    model,
    follow: bool = False,
    poll_s: float = 0.5,
    idle_s: float = 5.0,
    chunk_s: float = 0.5,
    on_event: Callable[[Event], None] | None = None,
    recogniser: StreamRecogniser | None = None,
) -> Sequence[Event]:
    """Recognise the gestures in a FASTRAK recording folder (stations 1-4).

    **Arguments:**

    - `path`: the recording folder (``gesture-prims record --out``).
    - `model`: a fitted model (see `StreamRecogniser`).
    - `follow`: keep reading while the recorder appends (live); stop after `idle_s`
      seconds without new frames. Otherwise replay the recording. Either way frames are
      pushed in chunks of `chunk_s` seconds (a backlog too).
    - `poll_s`: seconds between reads in follow mode.
    - `on_event`: called with every event as it is found.
    - `recogniser`: a configured `StreamRecogniser` (default: one with the defaults).

    **Returns:** every event, in time order.
    """
    path = Path(check_path("path", path))
    if recogniser is not None and not isinstance(recogniser, StreamRecogniser):
        raise InputError(
            f"recogniser: expected a StreamRecogniser or None, got {type(recogniser).__name__}"
        )
    events: list[Event] = []

    def emit(new):
        for ev in new:
            if on_event is not None:
                on_event(ev)
        events.extend(new)

    if not follow:
        times, angles = recording_angles(path)
        if times.size < 3:
            raise InputError(f"{path}: fewer than 3 complete frames of stations 1-4")
        rec = recogniser or StreamRecogniser(model)  # the recording is named first
        for_each = recognise_stream(rec, times, angles, chunk_s)
        emit(for_each)
        return events
    rec = recogniser or StreamRecogniser(model)
    seen, last_new = -np.inf, time.monotonic()
    while time.monotonic() - last_new < idle_s:
        try:
            times, angles = recording_angles(path)
        except InputError:
            times, angles = np.zeros(0), np.zeros((0, 4))
        fresh = times > seen
        if np.any(fresh):
            emit(_push_chunks(rec, times[fresh], angles[fresh], chunk_s))
            seen, last_new = float(times[-1]), time.monotonic()
        time.sleep(poll_s)
    emit(rec.flush())
    return events
